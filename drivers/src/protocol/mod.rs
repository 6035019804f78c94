//! Board protocol v1, sans-I/O: framing ([`frame`]) and messages ([`message`]).
//!
//! See `docs/protocol.md` for the byte-by-byte description.

pub mod frame;
pub mod message;

pub use frame::{FrameDecoder, FrameStats, encode_frame, MAX_PAYLOAD_LEN};
pub use message::{HostDecoder, MessageError, NackCode, Request, Response, msg};

/// Protocol version spoken by this crate.
pub const PROTOCOL_VERSION: u8 = 1;
