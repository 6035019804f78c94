//! The simulated sensor block: a first-class product feature (`strapcal calibrate --mock`).
//!
//! - [`block`]: what a block is (TOML description or seeded draw within datasheet ranges);
//! - [`air`]: a simulated temperature chamber's air, shared by the chamber and the block;
//! - [`analog`]: its analog front end and 24-bit ADC, sample by sample;
//! - [`noise`]: extra noise processes (bias instability, rate ramp, channel ripple);
//! - [`device`]: its firmware logic, sans-I/O (protocol v2's model slots and compensated
//!   output in `model_memory`);
//! - [`motion`]: how it moves (orientation and table rate → what its sensors feel);
//! - [`table`]: a rate table that really turns (attitude integrated per sample, ramps,
//!   wobble, ripple, bumps);
//! - [`truth`]: the sensor triads' true coefficients, what a sensor calibration should find;
//! - [`thermal`]: the block's thermal behaviour (temperature coefficients, following the
//!   air, the t1/t2 gradient, hysteresis), off unless the description has `[thermal]`;
//! - [`positioner`]: a simulated motorized positioner / rate table (docs/rig.md protocol);
//! - three ways to reach it: [`SimBoard`] (a [`crate::Board`] without bytes, fastest),
//!   [`in_process`] (protocol v1 over an in-process pipe) and [`PtyBoardServer`] (protocol v1
//!   on a pseudo-terminal, through the real `serialport` path);
//! - [`canopen_node`]: the block as a CANopen node on a CAN bus; [`can_in_process`] and
//!   [`SlcanBlockServer`] put it on a simulated bus, in-process or behind slcan on a pty;
//! - [`slcan_adapter`]: a simulated slcan USB-CAN adapter bridging a byte stream or a pty to
//!   a [`crate::can::SimBus`];
//! - [`tap`]: a recording tap between a host and the firmware (requests kept, answers
//!   rewritten), for tests of how a host treats a board.

pub mod air;
pub mod analog;
pub mod block;
mod can_block;
pub mod canopen_node;
pub mod chamber_server;
mod command_lines;
pub mod device;
pub mod firmware;
mod model_memory;
pub mod motion;
pub mod noise;
pub mod positioner;
mod pty;
mod sim_board;
pub mod slcan_adapter;
pub mod table;
pub mod tap;
pub mod thermal;
mod thermal_spec;
pub mod truth;

pub use air::{AirHandle, AirSettings, AirSnapshot};
pub use block::BlockSpec;
pub use can_block::{SlcanBlockServer, can_in_process};
pub use chamber_server::PtyChamberServer;
pub use device::SimDevice;
pub use firmware::Pacing;
pub use motion::{MotionHandle, MotionSite, MotionState};
pub use positioner::{PtyPositionerServer, SimPositioner};
pub use pty::PtyBoardServer;
pub use sim_board::SimBoard;
pub use slcan_adapter::SlcanPtyAdapter;
pub use table::{TableBump, TableImperfections, TableMotion, TableReadout};
pub use thermal::{
    BlockTemperatures, ChannelThermal, TemperatureTransfer, ThermalProbe, ThermalSpec,
};
pub use truth::SensorTruth;

use crate::transport::{LinkSettings, StreamBoard};

/// The simulated block behind protocol v1 on an in-process pipe. Needs a tokio runtime.
pub fn in_process(device: SimDevice, link: LinkSettings) -> StreamBoard<tokio::io::DuplexStream> {
    let (host, board) = tokio::io::duplex(64 * 1024);
    let name = format!("mock:in-process ({})", device.spec().serial);
    tokio::spawn(firmware::serve(device, board, Pacing::Simulated));
    StreamBoard::new(host, name, link)
}
