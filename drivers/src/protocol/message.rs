//! Message layer: typed requests (host → board) and responses (board → host).

use crate::board::{ChannelCoefficients, Identity, InputSource, LinkStats, Sample};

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
    /// Any other code.
    Other(u8),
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
    /// What is wrong.
    pub reason: String,
}

/// Host-side decoder: frames → responses, with link counters and sample-sequence tracking.
#[derive(Debug)]
pub struct HostDecoder {
    _todo: (),
}
