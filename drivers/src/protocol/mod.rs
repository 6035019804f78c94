//! Board protocol v1, sans-I/O: framing ([`frame`]), messages ([`message`]) and the stream
//! decoders for each end of the link ([`HostDecoder`], [`DeviceDecoder`]).
//!
//! See `docs/protocol.md` for the byte-by-byte description.

mod decoder;
pub mod frame;
pub mod message;

pub use frame::{FrameDecoder, FrameStats, MAX_PAYLOAD_LEN, crc16, encode_frame, max_encoded_len};
pub use message::{
    DeviceDecoder, HostDecoder, MAX_CHANNELS, MessageError, NackCode, Request, Response, msg,
};

/// Protocol version spoken by this crate.
pub const PROTOCOL_VERSION: u8 = 1;

/// Default line settings of a serial link: 921600 baud, 8 data bits, no parity, 1 stop bit.
pub const DEFAULT_BAUD_RATE: u32 = 921_600;
