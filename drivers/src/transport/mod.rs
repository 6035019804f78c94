//! Transports: byte streams that carry protocol v1, and the host-side board over them.
//!
//! A transport is a byte stream (`AsyncRead + AsyncWrite`); [`StreamBoard`] speaks protocol
//! v1 over any of them: a serial port ([`serial`]), a pseudo-terminal, or an in-process
//! `tokio::io::duplex` pipe.

pub mod serial;
mod stream_board;

pub use serial::{
    LineFull, SerialSettings, open_serial, serial_bridge, serial_bridge_with, serial_ports,
};
pub use stream_board::{LinkSettings, StreamBoard};
