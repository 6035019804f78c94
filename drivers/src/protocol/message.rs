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

use crate::board::{
    ChannelCoefficients, CompensatedSample, Identity, InputSource, ModelStatus, OutputMode, Sample,
};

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
    /// v2 MODEL_STATUS, empty body.
    pub const MODEL_STATUS: u8 = 0x08;
    /// v2 WRITE_MODEL: slot u8, offset u32, len u16, data, crc u32.
    pub const WRITE_MODEL: u8 = 0x09;
    /// v2 READ_MODEL: slot u8, offset u32, len u16.
    pub const READ_MODEL: u8 = 0x0A;
    /// v2 ACTIVATE_MODEL: slot u8, image_len u32, image_crc u32.
    pub const ACTIVATE_MODEL: u8 = 0x0B;
    /// v2 SET_OUTPUT: mode u8.
    pub const SET_OUTPUT: u8 = 0x0C;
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
    /// v2 MODEL_SLOTS (answers MODEL_STATUS).
    pub const MODEL_SLOTS: u8 = 0x85;
    /// v2 MODEL_DATA (answers READ_MODEL): slot u8, offset u32, len u16, data, crc u32.
    pub const MODEL_DATA: u8 = 0x86;
    /// v2 COMPENSATED: sequence u32, timestamp_us u64, status u8, 8 × f32.
    pub const COMPENSATED: u8 = 0x87;
}

/// The most data bytes one WRITE_MODEL or MODEL_DATA carries.
pub const MAX_MODEL_CHUNK: usize = 512;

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
    /// 0x07 (v2) a model chunk's CRC does not match, or the image to activate does not
    /// verify.
    BadImage,
    /// 0x08 (v2) SET_OUTPUT compensated without an active model.
    NoModel,
    /// Any other code (never 1–8: those decode to the named variants).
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
            Self::BadImage => 7,
            Self::NoModel => 8,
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
            7 => Self::BadImage,
            8 => Self::NoModel,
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
            Self::BadImage => "model data or image does not verify",
            Self::NoModel => "no active model",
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
            Self::BadImage => "bad image",
            Self::NoModel => "no model",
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
    /// v2 MODEL_STATUS.
    ModelStatus,
    /// v2 WRITE_MODEL (the CRC is computed when encoding, checked when decoding).
    WriteModel {
        /// 0 = A, 1 = B.
        slot: u8,
        /// Byte offset in the slot.
        offset: u32,
        /// At most [`MAX_MODEL_CHUNK`] bytes.
        data: Vec<u8>,
    },
    /// v2 READ_MODEL.
    ReadModel {
        /// 0 = A, 1 = B.
        slot: u8,
        /// Byte offset in the slot.
        offset: u32,
        /// Bytes wanted, at most [`MAX_MODEL_CHUNK`].
        len: u16,
    },
    /// v2 ACTIVATE_MODEL.
    ActivateModel {
        /// 0 = A, 1 = B.
        slot: u8,
        /// The image's length, bytes.
        image_len: u32,
        /// The image's CRC-32C (its header's).
        image_crc: u32,
    },
    /// v2 SET_OUTPUT.
    SetOutput(OutputMode),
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
    /// v2 MODEL_SLOTS.
    ModelSlots(ModelStatus),
    /// v2 MODEL_DATA (CRC checked when decoding).
    ModelData {
        /// 0 = A, 1 = B.
        slot: u8,
        /// Byte offset in the slot.
        offset: u32,
        /// The bytes.
        data: Vec<u8>,
    },
    /// v2 COMPENSATED.
    Compensated(CompensatedSample),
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
            Self::ModelStatus => msg::MODEL_STATUS,
            Self::WriteModel { .. } => msg::WRITE_MODEL,
            Self::ReadModel { .. } => msg::READ_MODEL,
            Self::ActivateModel { .. } => msg::ACTIVATE_MODEL,
            Self::SetOutput(_) => msg::SET_OUTPUT,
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
            Self::WriteModel { data, .. } => decode::check_chunk(msg::WRITE_MODEL, data.len()),
            Self::ReadModel { len, .. } => decode::check_chunk(msg::READ_MODEL, usize::from(*len)),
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
            Self::ModelSlots(_) => msg::MODEL_SLOTS,
            Self::ModelData { .. } => msg::MODEL_DATA,
            Self::Compensated(_) => msg::COMPENSATED,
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
            Self::ModelData { data, .. } => decode::check_chunk(msg::MODEL_DATA, data.len()),
            Self::ModelSlots(_) | Self::Compensated(_) => Ok(()),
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
