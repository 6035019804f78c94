//! The [`Board`] trait: one connected sensor block's ADC board, as procedures see it.
//!
//! Real drivers ([`crate::transport::StreamBoard`] over a serial port or any byte stream) and
//! the simulated block ([`crate::mock::SimBoard`]) implement it, so every procedure runs on
//! both. Codes are raw signed ADC codes; the nominal conversion is
//! `v_nominal = code · adc_full_scale_v / 2^(adc_bits − 1)`.

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

use crate::{Result, SerialNumber};

/// What a channel's ADC input is switched to (SET_INPUT).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum InputSource {
    /// The sensor's output (normal operation).
    Sensor = 0,
    /// Input shorted: the channel measures its own zero offset.
    Zero = 1,
    /// The reference voltage U_ref.
    Reference = 2,
}

impl InputSource {
    /// The wire code of this input (protocol v1, SET_INPUT).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The input for a wire code, if it is one.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Sensor),
            1 => Some(Self::Zero),
            2 => Some(Self::Reference),
            _ => None,
        }
    }
}

/// What a board says about itself (IDENTITY).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    /// Board protocol version (1).
    pub protocol_version: u8,
    /// The block's factory serial number.
    pub serial: SerialNumber,
    /// Firmware version text.
    pub firmware_version: String,
    /// Number of ADC channels.
    pub channel_count: u8,
    /// ADC resolution in bits (codes are signed, ±2^(bits−1)).
    pub adc_bits: u8,
    /// Voltage of a full-scale code, in volts.
    pub adc_full_scale_v: f64,
    /// Highest sample rate the board supports, in Hz.
    pub max_sample_rate_hz: u32,
    /// One name per channel, in channel order.
    pub channel_names: Vec<String>,
}

impl Identity {
    /// Nominal volts per ADC code: `adc_full_scale_v / 2^(adc_bits − 1)`.
    pub fn volts_per_code(&self) -> f64 {
        self.adc_full_scale_v / f64::from(1u32 << (self.adc_bits.clamp(2, 32) - 1))
    }

    /// Largest positive code; a sample at `code_max()` or `−code_max() − 1` is saturated.
    pub fn code_max(&self) -> i32 {
        ((1i64 << (self.adc_bits.clamp(2, 32) - 1)) - 1) as i32
    }

    /// Channel mask with every channel enabled.
    pub fn all_channels_mask(&self) -> u32 {
        if self.channel_count >= 32 {
            u32::MAX
        } else {
            (1u32 << self.channel_count) - 1
        }
    }
}

/// One SAMPLES frame: raw codes of the enabled channels, in ascending channel order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sample {
    /// Sequence number, 0 at START_STREAM, +1 per frame, wrapping at 2^32.
    pub sequence: u32,
    /// Board timestamp in microseconds.
    pub timestamp_us: u64,
    /// Raw signed ADC codes of the enabled channels.
    pub codes: Vec<i32>,
}

/// One channel's coefficients as stored in the block's NVM.
///
/// A corrected reading is `(v_nominal − offset_v) / gain`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChannelCoefficients {
    /// Zero offset in nominal volts.
    pub offset_v: f64,
    /// Gain relative to the nominal code-to-volt conversion (dimensionless, ≈ 1).
    pub gain: f64,
}

/// Link health counters kept by a host driver.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkStats {
    /// Frames that decoded and passed CRC.
    pub frames_ok: u64,
    /// Frames dropped for a CRC mismatch.
    pub crc_errors: u64,
    /// Frames dropped for invalid COBS or being too short to hold a CRC.
    pub framing_errors: u64,
    /// Frames dropped for exceeding the maximum frame length.
    pub oversize_frames: u64,
    /// Frames that passed CRC but whose payload is not a valid message.
    pub malformed: u64,
    /// SAMPLES frames missing from the sequence (gaps in the sequence number).
    pub lost_samples: u64,
}

impl LinkStats {
    /// Whether any frame was lost or dropped.
    pub fn has_errors(&self) -> bool {
        self.crc_errors
            + self.framing_errors
            + self.oversize_frames
            + self.malformed
            + self.lost_samples
            > 0
    }
}

/// One connected block's ADC board.
///
/// Methods map one-to-one to protocol v1 requests; each waits for the board's answer and
/// fails with [`crate::ErrorKind::Timeout`] if none comes, [`crate::ErrorKind::Nack`] if the
/// board refuses, and [`crate::ErrorKind::Disconnected`] if the link is gone.
#[async_trait]
pub trait Board: Send {
    /// IDENTIFY → IDENTITY.
    async fn identify(&mut self) -> Result<Identity>;
    /// CONFIGURE: sample rate in Hz and the mask of enabled channels (bit i = channel i).
    async fn configure(&mut self, sample_rate_hz: u32, channel_mask: u32) -> Result<()>;
    /// SET_INPUT: switch the channels in `channel_mask` to `input`.
    async fn set_input(&mut self, channel_mask: u32, input: InputSource) -> Result<()>;
    /// START_STREAM: samples start flowing; sequence numbers restart at 0.
    async fn start_stream(&mut self) -> Result<()>;
    /// STOP_STREAM: samples stop; samples still in flight are discarded.
    async fn stop_stream(&mut self) -> Result<()>;
    /// Waits for at least one sample and appends up to `max` to `out`.
    async fn read_samples(&mut self, out: &mut Vec<Sample>, max: usize) -> Result<()>;
    /// WRITE_COEFFICIENTS into the block's NVM, one entry per channel.
    async fn write_coefficients(&mut self, coefficients: &[ChannelCoefficients]) -> Result<()>;
    /// READ_COEFFICIENTS from the block's NVM.
    async fn read_coefficients(&mut self) -> Result<Vec<ChannelCoefficients>>;
    /// Brings a board in an unknown state to a known one: not streaming, no samples in
    /// flight, the channels in `channel_mask` on their sensor inputs (a host that vanished
    /// mid-run leaves a board streaming, its inputs switched). The station calls it right after
    /// a successful IDENTIFY, before CONFIGURE.
    ///
    /// The default sends STOP_STREAM (an idle board ACKs it without effect; no SAMPLES follow
    /// its ACK, `docs/protocol.md` §7.1), which discards what was in flight, then SET_INPUT
    /// sensor on `channel_mask` (skipped for an empty mask).
    async fn reset_to_known_state(&mut self, channel_mask: u32) -> Result<()> {
        self.stop_stream().await?;
        if channel_mask != 0 {
            self.set_input(channel_mask, InputSource::Sensor).await?;
        }
        Ok(())
    }
    /// Link health counters since the board was opened.
    fn link_stats(&self) -> LinkStats {
        LinkStats::default()
    }
    /// Where the board is, for messages (`serial:/dev/ttyUSB0`, `mock:in-process`).
    fn describe(&self) -> String;
}
