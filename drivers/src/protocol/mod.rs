//! Board protocol v1 and v2, sans-I/O: framing ([`frame`]), messages ([`message`]) and the stream
//! decoders for each end of the link ([`HostDecoder`], [`DeviceDecoder`]).
//!
//! See `docs/protocol.md` for the byte-by-byte description.

mod decoder;
pub mod frame;
pub mod message;

pub use frame::{FrameDecoder, FrameStats, MAX_PAYLOAD_LEN, crc16, encode_frame, max_encoded_len};
pub use message::{
    DeviceDecoder, HostDecoder, MAX_CHANNELS, MAX_MODEL_CHUNK, MessageError, NackCode, Request,
    Response, msg,
};

/// The highest protocol version spoken by this crate (v2: the model image and compensated
/// output, `docs/protocol.md` §9); a host speaks every version in [`SUPPORTED_VERSIONS`].
pub const PROTOCOL_VERSION: u8 = 2;

/// The versions a host of this crate talks to: v1 (channel coefficients only) and v2.
pub const SUPPORTED_VERSIONS: [u8; 2] = [1, 2];

/// Default line settings of a serial link: 921600 baud, 8 data bits, no parity, 1 stop bit.
pub const DEFAULT_BAUD_RATE: u32 = 921_600;
