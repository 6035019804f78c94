//! slcan (Lawicel): CAN through a USB-serial adapter speaking an ASCII line protocol.
//!
//! [`codec`] is the line syntax, sans-I/O; [`SlcanBus`] is the host side over any tokio byte
//! stream (a serial port through [`crate::transport::serial_bridge`], a pty, an in-process
//! pipe) and implements [`crate::can::CanBus`].

pub mod codec;
mod host;

pub use codec::{SlcanBitrate, SlcanDecoder, SlcanLine, SlcanParseError};
pub use host::{SlcanBus, open_slcan};
