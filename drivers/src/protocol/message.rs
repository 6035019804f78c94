//! Message layer: typed requests (host → board) and responses (board → host).
//!
//! A payload is one message-type byte ([`msg`]) followed by the body; all integers are
//! little-endian, floats IEEE-754 binary64 little-endian. [`Request::decode`] and
//! [`Response::decode`] accept exactly the payloads `docs/protocol.md` describes and return a
//! [`MessageError`] (never panic) for anything else; `validate` tells whether a value can be
//! encoded faithfully, and for every value that passes it, `decode(encode(m)) == m`.

mod decode;
mod encode;

use std::fmt;

use crate::board::{ChannelCoefficients, Identity, InputSource, Sample};

pub use super::decoder::{DeviceDecoder, HostDecoder};
use super::frame::encode_frame;

/// Message type codes.
pub mod msg {
    /// IDENTIFY (host → board), empty body.
    pub const IDENTIFY: u8 = 0x01;
    /// CONFIGURE: sample_rate_hz u32, channel_mask u32.
    pub const CONFIGURE: u8 = 0x02;
    /// SET_INPUT: channel_mask u32, input u8.
    pub const SET_INPUT: u8 = 0x03;
    /// START_STREAM, empty body.
    pub const START_STREAM: u8 = 0x04;
    /// STOP_STREAM, empty body.
    pub const STOP_STREAM: u8 = 0x05;
    /// WRITE_COEFFICIENTS: count u8, count × (offset_v f64, gain f64).
    pub const WRITE_COEFFICIENTS: u8 = 0x06;
    /// READ_COEFFICIENTS, empty body.
    pub const READ_COEFFICIENTS: u8 = 0x07;
    /// ACK: request type u8.
    pub const ACK: u8 = 0x80;
    /// NACK: request type u8, error code u8.
    pub const NACK: u8 = 0x81;
    /// IDENTITY.
    pub const IDENTITY: u8 = 0x82;
    /// SAMPLES: sequence u32, timestamp_us u64, n × i32.
    pub const SAMPLES: u8 = 0x83;
    /// COEFFICIENTS: count u8, count × (offset_v f64, gain f64).
    pub const COEFFICIENTS: u8 = 0x84;
}

/// Most channels a board can have (channel masks are `u32`); bounds every per-channel list.
pub const MAX_CHANNELS: usize = 32;

/// Length of the SAMPLES body before the codes: sequence u32 + timestamp_us u64.
pub const SAMPLES_HEADER_LEN: usize = 12;

/// NACK error codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NackCode {
    /// 0x01 unknown message type.
    UnknownMessage,
    /// 0x02 body length wrong for the message type.
    BadLength,
    /// 0x03 a parameter is out of range (rate, mask, input, count, non-finite value).
    BadParameter,
    /// 0x04 not allowed while streaming.
    Busy,
    /// 0x05 NVM write failed.
    NvmFailure,
    /// 0x06 START_STREAM before CONFIGURE.
    NotConfigured,
    /// Any other code (never 1–6: those decode to the named variants).
    Other(u8),
}

impl NackCode {
    /// The wire code.
    pub fn code(self) -> u8 {
        match self {
            Self::UnknownMessage => 1,
            Self::BadLength => 2,
            Self::BadParameter => 3,
            Self::Busy => 4,
            Self::NvmFailure => 5,
            Self::NotConfigured => 6,
            Self::Other(code) => code,
        }
    }

    /// The NACK code for a wire code; unlisted codes become [`NackCode::Other`].
    pub fn from_code(code: u8) -> Self {
        match code {
            1 => Self::UnknownMessage,
            2 => Self::BadLength,
            3 => Self::BadParameter,
            4 => Self::Busy,
            5 => Self::NvmFailure,
            6 => Self::NotConfigured,
            other => Self::Other(other),
        }
    }

    /// What the code means, for operators.
    pub fn description(self) -> &'static str {
        match self {
            Self::UnknownMessage => "unknown message type",
            Self::BadLength => "message body has the wrong length",
            Self::BadParameter => "a parameter is out of range",
            Self::Busy => "not allowed while streaming",
            Self::NvmFailure => "non-volatile memory write failed",
            Self::NotConfigured => "START_STREAM before CONFIGURE",
            Self::Other(_) => "unknown NACK code",
        }
    }

    /// The code's name in `docs/protocol.md` §5 ("busy", "NVM failure", …); `None` for
    /// codes §5 does not list.
    pub fn name(self) -> Option<&'static str> {
        Some(match self {
            Self::UnknownMessage => "unknown message",
            Self::BadLength => "bad length",
            Self::BadParameter => "bad parameter",
            Self::Busy => "busy",
            Self::NvmFailure => "NVM failure",
            Self::NotConfigured => "not configured",
            Self::Other(_) => return None,
        })
    }
}

/// The §5 name and the code, `busy (NACK code 4)`; unlisted codes read
/// `unknown NACK code 99`, as §5 asks hosts to report them.
impl fmt::Display for NackCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(name) => write!(f, "{name} (NACK code {})", self.code()),
            None => write!(f, "unknown NACK code {}", self.code()),
        }
    }
}

/// Host → board requests.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// IDENTIFY.
    Identify,
    /// CONFIGURE.
    Configure {
        /// Sample rate in Hz.
        sample_rate_hz: u32,
        /// Enabled channels, bit i = channel i.
        channel_mask: u32,
    },
    /// SET_INPUT.
    SetInput {
        /// Channels to switch.
        channel_mask: u32,
        /// What to switch them to.
        input: InputSource,
    },
    /// START_STREAM.
    StartStream,
    /// STOP_STREAM.
    StopStream,
    /// WRITE_COEFFICIENTS.
    WriteCoefficients(Vec<ChannelCoefficients>),
    /// READ_COEFFICIENTS.
    ReadCoefficients,
}

/// Board → host responses.
#[derive(Debug, Clone, PartialEq)]
pub enum Response {
    /// ACK of request type `request`.
    Ack {
        /// The acknowledged request's type code.
        request: u8,
    },
    /// NACK of request type `request`.
    Nack {
        /// The refused request's type code.
        request: u8,
        /// Why.
        code: NackCode,
    },
    /// IDENTITY.
    Identity(Identity),
    /// SAMPLES.
    Samples(Sample),
    /// COEFFICIENTS.
    Coefficients(Vec<ChannelCoefficients>),
}

/// A payload that passed CRC but is not a valid message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed message type 0x{message_type:02x}: {reason}")]
pub struct MessageError {
    /// The payload's message type byte (0 if the payload was empty).
    pub message_type: u8,
    /// The NACK code a board answers this with ([`NackCode::UnknownMessage`],
    /// [`NackCode::BadLength`] or [`NackCode::BadParameter`]).
    pub code: NackCode,
    /// What is wrong.
    pub reason: String,
}

impl MessageError {
    /// An error about message type `message_type`.
    pub fn new(message_type: u8, code: NackCode, reason: impl Into<String>) -> Self {
        Self {
            message_type,
            code,
            reason: reason.into(),
        }
    }

    /// The NACK a board sends for a request that failed to decode with this error.
    pub fn to_nack(&self) -> Response {
        Response::Nack {
            request: self.message_type,
            code: self.code,
        }
    }
}

impl Request {
    /// This request's message type code ([`msg`]).
    pub fn message_type(&self) -> u8 {
        match self {
            Self::Identify => msg::IDENTIFY,
            Self::Configure { .. } => msg::CONFIGURE,
            Self::SetInput { .. } => msg::SET_INPUT,
            Self::StartStream => msg::START_STREAM,
            Self::StopStream => msg::STOP_STREAM,
            Self::WriteCoefficients(_) => msg::WRITE_COEFFICIENTS,
            Self::ReadCoefficients => msg::READ_COEFFICIENTS,
        }
    }

    /// Appends the payload (type byte + body, no CRC, no framing) to `out`.
    ///
    /// Values that fail [`Request::validate`] are encoded with lists cut to 255 entries, and
    /// the board will refuse them.
    pub fn encode(&self, out: &mut Vec<u8>) {
        encode::request(self, out);
    }

    /// Decodes a payload (type byte + body).
    pub fn decode(payload: &[u8]) -> Result<Request, MessageError> {
        decode::request(payload)
    }

    /// Whether this request is encodable and acceptable at the message level: at most
    /// [`MAX_CHANNELS`] coefficients, all finite.
    pub fn validate(&self) -> Result<(), MessageError> {
        match self {
            Self::WriteCoefficients(coefficients) => {
                decode::check_coefficients(msg::WRITE_COEFFICIENTS, coefficients, true)
            }
            _ => Ok(()),
        }
    }

    /// The complete wire frame of this request.
    pub fn to_frame(&self) -> Vec<u8> {
        let mut out = Vec::new();
        self.write_frame(&mut out);
        out
    }

    /// Appends the complete wire frame of this request to `out`.
    pub fn write_frame(&self, out: &mut Vec<u8>) {
        let mut payload = Vec::with_capacity(64);
        self.encode(&mut payload);
        encode_frame(&payload, out);
    }
}

impl Response {
    /// This response's message type code ([`msg`]).
    pub fn message_type(&self) -> u8 {
        match self {
            Self::Ack { .. } => msg::ACK,
            Self::Nack { .. } => msg::NACK,
            Self::Identity(_) => msg::IDENTITY,
            Self::Samples(_) => msg::SAMPLES,
            Self::Coefficients(_) => msg::COEFFICIENTS,
        }
    }

    /// Appends the payload (type byte + body, no CRC, no framing) to `out`.
    ///
    /// Values that fail [`Response::validate`] are encoded with texts cut to 255 bytes and
    /// lists to 255 entries; the receiver then rejects or misreads them.
    pub fn encode(&self, out: &mut Vec<u8>) {
        encode::response(self, out);
    }

    /// Decodes a payload (type byte + body).
    pub fn decode(payload: &[u8]) -> Result<Response, MessageError> {
        decode::response(payload)
    }

    /// Whether this response can be encoded so that it decodes back to itself: IDENTITY
    /// rules (see `docs/protocol.md`), at most [`MAX_CHANNELS`] codes or coefficients.
    pub fn validate(&self) -> Result<(), MessageError> {
        match self {
            Self::Ack { .. } | Self::Nack { .. } => Ok(()),
            Self::Identity(identity) => decode::check_identity(identity),
            Self::Samples(sample) if sample.codes.len() > MAX_CHANNELS => Err(MessageError::new(
                msg::SAMPLES,
                NackCode::BadParameter,
                format!("{} codes, at most {MAX_CHANNELS}", sample.codes.len()),
            )),
            Self::Samples(_) => Ok(()),
            Self::Coefficients(coefficients) => {
                decode::check_coefficients(msg::COEFFICIENTS, coefficients, false)
            }
        }
    }

    /// The complete wire frame of this response.
    pub fn to_frame(&self) -> Vec<u8> {
        let mut out = Vec::new();
        self.write_frame(&mut out);
        out
    }

    /// Appends the complete wire frame of this response to `out`.
    pub fn write_frame(&self, out: &mut Vec<u8>) {
        let mut payload = Vec::with_capacity(64);
        self.encode(&mut payload);
        encode_frame(&payload, out);
    }
}
