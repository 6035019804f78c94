//! CAN: frames, the bus trait and its adapters, and CANopen on top.
//!
//! - [`frame`]: CAN frames (11/29-bit ids, 0–8 bytes, RTR) and bus errors;
//! - [`bus`]: the [`CanBus`] trait and the in-process [`SimBus`];
//! - `socketcan` (Linux only): a kernel CAN interface through the `socketcan` crate;
//! - [`slcan`]: the slcan (Lawicel) ASCII protocol of USB-serial CAN adapters, host side.
//! - [`open_bus`]: a bus from a selector (`slcan:/dev/ttyACM0@500000`, `socketcan:can0`);
//! - [`CanBoard`]: the [`crate::Board`] trait over CANopen;
//! - [`canopen`]: a CiA 301 subset (NMT, heartbeat, SYNC, SDO, TPDO) written for strapcal.

pub mod board;
pub mod bus;
pub mod canopen;
pub mod frame;
mod open;
pub mod slcan;
#[cfg(target_os = "linux")]
pub mod socketcan;

pub use board::{CanBoard, CanSettings};
pub use bus::{CanBus, SimBus, SimBusNode, SimFault};
pub use frame::{BusError, CanEvent, CanFrame, CanId};
pub use open::open_bus;
