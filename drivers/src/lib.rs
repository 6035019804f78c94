//! strapcal-drivers: how the station reaches a sensor block's ADC board.
//!
//! Three layers, none of which knows about SQL or HTTP:
//! - [`protocol`]: board protocol v1 and v2 (COBS frames with CRC-16/CCITT-FALSE), sans-I/O;
//! - [`transport`]: byte streams that carry it (serial port through `serialport`, any tokio
//!   byte stream) and the host side of the protocol, [`transport::StreamBoard`];
//! - [`mock`]: the simulated sensor block (A-30 accelerometers, DNG-15 gyros, 24-bit ADC),
//!   reachable in-process, over a pseudo-terminal, or directly as a [`Board`].
//!
//! - [`rig`]: how the block gets to each position or rate (operator prompts, a serial
//!   positioner / rate table, or the simulation).
//! - [`nvm`]: the calibrated model as the block keeps it (the NVM image, its A/B slots, the
//!   compensation a board computes with it, and the host's write and read-back).
//! - [`chamber`]: the temperature chamber the block sits in, a part of its own next to the
//!   rig (operator prompts, a serial chamber controller, or the simulated chamber's air).
//!
//! Procedures are written against the small async [`Board`], [`Rig`] and [`Chamber`] traits.

mod answer;
pub mod board;
pub mod can;
pub mod chamber;
pub mod error;
mod line_link;
pub mod mock;
pub mod nvm;
pub mod protocol;
pub mod rig;
pub mod serial_number;
pub mod transport;

pub use board::{
    Board, ChannelCoefficients, CompensatedSample, Identity, InputSource, LinkStats, ModelStatus,
    OutputMode, Sample, SlotStatus,
};
pub use chamber::{Chamber, ChamberLimits, ChamberState, ChamberStatus};
pub use error::{Error, ErrorKind, Result};
pub use rig::{Orientation, RateCommand, Rig};
pub use serial_number::SerialNumber;
