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
    /// Board protocol version (1 or 2).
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
    /// Protocol v2: what the board can do beyond v1 ([`capability`]); empty for v1.
    #[serde(default)]
    pub capabilities: Vec<u8>,
}

/// Capability codes of a v2 IDENTITY (`docs/protocol.md` §10.1).
pub mod capability {
    /// The model image requests: MODEL_STATUS, WRITE_MODEL, READ_MODEL, ACTIVATE_MODEL.
    pub const MODEL_IMAGE: u8 = 1;
    /// SET_OUTPUT and the COMPENSATED stream.
    pub const COMPENSATED_OUTPUT: u8 = 2;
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

    /// Whether the board announced capability `code` ([`capability`]).
    pub fn has_capability(&self, code: u8) -> bool {
        self.protocol_version >= 2 && self.capabilities.contains(&code)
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

/// What a v2 board's stream carries (SET_OUTPUT).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum OutputMode {
    /// SAMPLES: raw ADC codes (the power-up mode, and v1's only one).
    Raw = 0,
    /// COMPENSATED: the active model applied, engineering units.
    Compensated = 1,
}

impl OutputMode {
    /// The mode for a wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Raw),
            1 => Some(Self::Compensated),
            _ => None,
        }
    }
}

/// One COMPENSATED frame: the block's outputs with its active model applied, block frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompensatedSample {
    /// Sequence number, as SAMPLES.
    pub sequence: u32,
    /// Board timestamp, µs.
    pub timestamp_us: u64,
    /// Status bits (`crate::nvm::CompensationStatus`).
    pub status: u8,
    /// Specific force x, y, z, m/s².
    pub accel_mps2: [f32; 3],
    /// Angular rate x, y, z, rad/s.
    pub rate_rad_s: [f32; 3],
    /// The accelerometers' and gyros' temperature sensors, °C (NaN: not in the model).
    pub temperature_c: [f32; 2],
}

/// One image slot as a v2 board reports it (MODEL_STATUS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SlotStatus {
    /// Whether its commit record and image verify.
    pub valid: bool,
    /// The commit's generation (0 when not valid).
    pub generation: u32,
    /// The committed image's length, bytes.
    pub image_len: u32,
    /// The committed image's CRC-32C.
    pub image_crc: u32,
}

/// A v2 board's model slots (MODEL_STATUS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelStatus {
    /// The slot the board runs on (0 = A, 1 = B), `None` without a valid model.
    pub active: Option<u8>,
    /// The bytes one slot holds.
    pub slot_capacity: u32,
    /// The most data bytes one WRITE_MODEL or READ_MODEL carries.
    pub max_chunk: u16,
    /// Slots A and B.
    pub slots: [SlotStatus; 2],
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
    /// Protocol v2 MODEL_STATUS: the image slots. A v1 board has none.
    async fn model_status(&mut self) -> Result<ModelStatus> {
        Err(no_v2(self.describe(), "MODEL_STATUS"))
    }
    /// Protocol v2 WRITE_MODEL: `data` into the inactive `slot` at `offset`.
    async fn write_model_chunk(&mut self, slot: u8, offset: u32, data: &[u8]) -> Result<()> {
        let _ = (slot, offset, data);
        Err(no_v2(self.describe(), "WRITE_MODEL"))
    }
    /// Protocol v2 READ_MODEL: `len` bytes of `slot` from `offset`.
    async fn read_model_chunk(&mut self, slot: u8, offset: u32, len: u16) -> Result<Vec<u8>> {
        let _ = (slot, offset, len);
        Err(no_v2(self.describe(), "READ_MODEL"))
    }
    /// Protocol v2 ACTIVATE_MODEL: the board verifies the image in `slot` (its length and
    /// CRC-32C) and makes it the active model.
    async fn activate_model(&mut self, slot: u8, image_len: u32, image_crc: u32) -> Result<()> {
        let _ = (slot, image_len, image_crc);
        Err(no_v2(self.describe(), "ACTIVATE_MODEL"))
    }
    /// Protocol v2 SET_OUTPUT: raw codes or compensated outputs (while not streaming).
    async fn set_output(&mut self, mode: OutputMode) -> Result<()> {
        match mode {
            OutputMode::Raw => Ok(()),
            OutputMode::Compensated => Err(no_v2(self.describe(), "SET_OUTPUT")),
        }
    }
    /// Waits for at least one COMPENSATED frame and appends up to `max` to `out`.
    async fn read_compensated(
        &mut self,
        out: &mut Vec<CompensatedSample>,
        max: usize,
    ) -> Result<()> {
        let _ = (out, max);
        Err(no_v2(self.describe(), "COMPENSATED"))
    }
    /// Link health counters since the board was opened.
    fn link_stats(&self) -> LinkStats {
        LinkStats::default()
    }
    /// Where the board is, for messages (`serial:/dev/ttyUSB0`, `mock:in-process`).
    fn describe(&self) -> String;
}

/// The error of a v2 request on a board that does not speak it.
fn no_v2(board: String, what: &str) -> crate::Error {
    crate::Error::new(
        crate::ErrorKind::Protocol,
        format!(
            "{board} does not offer {what}: it speaks protocol v1 (channel coefficients only) \
             or lacks the capability (docs/protocol.md §10)"
        ),
    )
}
