//! What a simulated sensor block is: its description (TOML or a seeded draw) and truth.
//!
//! Defaults come from the datasheets in the method notes (section 1): A-30 pendulum
//! accelerometers (bias ±10 mg, scale-factor error ±100 ppm, ±30 g over ±10 V), DNG-15
//! gyros (drift ±45 °/h, g-sensitive drift ±5 °/h per g, output scale 690 ± 50 (°/h)/mA),
//! a 24-bit ADC. Every injected value is in [`BlockSpec`]; [`BlockSpec::random`] draws one
//! within the datasheet ranges from a seed, so the same seed always gives the same block.
//!
//! Block frame: X, Y, Z orthogonal, right-handed; the block rests level with Z up and X
//! pointing north, at [`Environment::latitude_deg`].

use rand::prelude::*;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::thermal::{ChannelThermal, ThermalSpec};
use crate::board::{ChannelCoefficients, Identity, capability};
use crate::protocol::{PROTOCOL_VERSION, Response};
use crate::{Error, ErrorKind, Result, SerialNumber};

/// Standard gravity used by the simulation, m/s² (method notes, section 1).
pub const G_MPS2: f64 = 9.81;
/// Earth rotation rate, rad/s.
pub const EARTH_RATE_RAD_S: f64 = 7.292115e-5;

/// A simulated block, everything injected into it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockSpec {
    /// Factory serial number.
    pub serial: SerialNumber,
    /// Firmware version reported in IDENTITY.
    #[serde(default = "default_firmware")]
    pub firmware_version: String,
    /// Board protocol version the firmware speaks: 2 (the default: model image and
    /// compensated output) or 1 (channel coefficients only, as the first boards).
    #[serde(default = "default_protocol_version")]
    pub protocol_version: u8,
    /// Seed of the noise generators (the noise sequence, not the block's parameters).
    #[serde(default)]
    pub noise_seed: u64,
    /// The ADC.
    #[serde(default)]
    pub adc: AdcSpec,
    /// The reference voltage source wired to the board's reference input.
    pub reference: ReferenceSourceSpec,
    /// Where and how the block rests.
    #[serde(default)]
    pub environment: Environment,
    /// Channels in board order.
    pub channels: Vec<ChannelSpec>,
    /// Injected faults (all off by default).
    #[serde(default)]
    pub faults: FaultSpec,
    /// Thermal behaviour ([`super::thermal`]); `None` (no `[thermal]` section, the default):
    /// the block sits at `environment.temperature_c` with no temperature coefficients.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thermal: Option<ThermalSpec>,
}

fn default_protocol_version() -> u8 {
    PROTOCOL_VERSION
}

fn default_firmware() -> String {
    "sim-1.0.0".to_owned()
}

/// The ADC shared by all channels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdcSpec {
    /// Resolution in bits (codes are signed).
    pub bits: u8,
    /// Voltage of the full-scale code, V.
    pub full_scale_v: f64,
    /// Highest sample rate, Hz.
    pub max_sample_rate_hz: u32,
    /// Time constant of the input settling after SET_INPUT, s.
    pub settling_tau_s: f64,
}

impl Default for AdcSpec {
    fn default() -> Self {
        Self {
            bits: 24,
            full_scale_v: 10.24,
            max_sample_rate_hz: 4000,
            settling_tau_s: 0.002,
        }
    }
}

/// The reference voltage source as it really is (the station only knows its certificate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSourceSpec {
    /// True DC value, V.
    pub true_v: f64,
    /// Amplitude of mains-like ripple, V (peak).
    #[serde(default)]
    pub ripple_amplitude_v: f64,
    /// Ripple frequency, Hz.
    #[serde(default = "default_ripple_hz")]
    pub ripple_hz: f64,
}

fn default_ripple_hz() -> f64 {
    50.0
}

fn default_bi_tau_min_s() -> f64 {
    0.1
}

fn default_bi_tau_max_s() -> f64 {
    1000.0
}

/// Where the block rests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Environment {
    /// Station latitude, degrees north.
    pub latitude_deg: f64,
    /// Block temperature, °C.
    pub temperature_c: f64,
}

impl Default for Environment {
    fn default() -> Self {
        Self {
            latitude_deg: 55.0,
            temperature_c: 25.0,
        }
    }
}

/// A sensitive axis of the block frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// X (north when level).
    X,
    /// Y (west when level).
    Y,
    /// Z (up when level).
    Z,
}

impl Axis {
    /// The axes in order X, Y, Z.
    pub const ALL: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    /// 0, 1, 2 for X, Y, Z (the component index in block-frame vectors).
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// What feeds a channel when its input is switched to the sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum SensorSpec {
    /// A-30 pendulum accelerometer.
    Accelerometer {
        /// Sensitive axis.
        axis: Axis,
        /// Zero offset, g (A-30: −10 … +10 mg).
        bias_g: f64,
        /// Scale-factor error, ppm (A-30: ±100 ppm).
        scale_error_ppm: f64,
        /// Output scale, V/g (A-30: 10 V / 30 g).
        v_per_g: f64,
        /// Cross-axis sensitivity (misalignment), dimensionless: the sensitivity of this
        /// sensor to the specific force along block X, Y, Z relative to its own axis'
        /// nominal 1. The entry of the sensor's own axis must be 0 (its scale error is
        /// `scale_error_ppm`). Default `[0, 0, 0]`; seeded draw U(−1, 1)·10⁻³ (1 mrad).
        #[serde(default)]
        cross_axis: [f64; 3],
    },
    /// DNG-15 dynamically tuned gyro used as a rate sensor.
    Gyro {
        /// Sensitive axis.
        axis: Axis,
        /// Drift independent of acceleration, °/h (DNG-15: ±45 °/h).
        bias_deg_h: f64,
        /// Drift proportional to acceleration along the axis, °/h per g (DNG-15: ±5).
        g_sensitivity_deg_h_per_g: f64,
        /// Scale-factor error, ppm (DNG-15 output scale 690 ± 50 (°/h)/mA: ±72 000 ppm).
        scale_error_ppm: f64,
        /// Output scale, V/(°/s) (60 °/s over 10 V).
        v_per_deg_s: f64,
        /// Cross-axis sensitivity (misalignment), dimensionless: the sensitivity of this
        /// sensor to the angular rate about block X, Y, Z relative to its own axis' nominal 1.
        /// The entry of the sensor's own axis must be 0. The g-sensitive drift stays on the
        /// own axis only. Default `[0, 0, 0]`; seeded draw U(−2, 2)·10⁻³.
        #[serde(default)]
        cross_axis: [f64; 3],
    },
    /// Temperature sensor.
    Temperature {
        /// Output scale, V/°C.
        v_per_c: f64,
        /// Output at 0 °C, V.
        offset_v: f64,
    },
}

/// One ADC channel: its analog path errors and what it measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelSpec {
    /// Channel name (ax, ay, az, gx, gy, gz, t1, t2).
    pub name: String,
    /// ADC-path zero offset, V (the channel calibration's `offset_v` truth).
    pub adc_offset_v: f64,
    /// ADC-path gain error, relative (the channel calibration's `gain` truth is 1 + this).
    pub adc_gain_error: f64,
    /// White noise of one sample, V rms.
    pub noise_v: f64,
    /// Random-walk drift of the offset, V/√s (0 = none).
    #[serde(default)]
    pub drift_v_per_sqrt_s: f64,
    /// Bias instability B (IEEE 952 flicker floor σ_A ≈ 0.664·B), V (0 = none). Simulated as
    /// a sum of first-order Gauss–Markov processes, one per decade of correlation time from
    /// `bias_instability_tau_min_s` to `bias_instability_tau_max_s`, each of standard
    /// deviation B·√(ln 10/π), which makes the two-sided spectrum ≈ B²/(2πf) in between.
    #[serde(default)]
    pub bias_instability_v: f64,
    /// Shortest Gauss–Markov correlation time of the bias instability, s.
    #[serde(default = "default_bi_tau_min_s")]
    pub bias_instability_tau_min_s: f64,
    /// Longest Gauss–Markov correlation time of the bias instability, s.
    #[serde(default = "default_bi_tau_max_s")]
    pub bias_instability_tau_max_s: f64,
    /// Rate ramp R: the offset grows by R·t, V/s (0 = none; σ_A = R·τ/√2).
    #[serde(default)]
    pub ramp_v_per_s: f64,
    /// Amplitude of a sinusoidal ripple on the channel itself (all inputs), V peak (0 = none).
    #[serde(default)]
    pub ripple_amplitude_v: f64,
    /// Frequency of the channel ripple, Hz.
    #[serde(default = "default_ripple_hz")]
    pub ripple_hz: f64,
    /// The sensor on this channel.
    pub sensor: SensorSpec,
    /// Temperature coefficients of this channel ([`super::thermal`]; all 0 by default, and
    /// only allowed with a `[thermal]` section).
    #[serde(default, skip_serializing_if = "ChannelThermal::is_zero")]
    pub thermal: ChannelThermal,
}

/// Faults to inject, for tests and demonstrations.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSpec {
    /// The link drops (board unplugged) after this many streamed samples.
    pub unplug_after_samples: Option<u64>,
    /// The board stops answering anything after this many streamed samples.
    pub silent_after_samples: Option<u64>,
    /// This channel's input is stuck at the positive full scale (a saturated channel).
    pub saturate_channel: Option<String>,
    /// NVM stores this much more on channel 0's offset than was written (readback mismatch).
    pub nvm_offset_corruption_v: Option<f64>,
    /// Which accepted WRITE_COEFFICIENTS requests (1 = the first since power-up)
    /// `nvm_offset_corruption_v` corrupts; empty = every one.
    pub nvm_corrupt_writes: Vec<u64>,
    /// These accepted writes (1 = the first) fail halfway: the NVM keeps the first half of
    /// the channels new and the rest as before, and the board answers NACK NVM failure.
    pub nvm_fail_writes: Vec<u64>,
    /// The board stores this write (1 = the first), does not acknowledge it, and stops
    /// answering anything (a board that dies while writing its NVM).
    pub nvm_silent_after_write: Option<u64>,
    /// A transient offset on every channel during a window of streamed samples.
    pub transient: Option<Transient>,
    /// The board is streaming when the host connects (1 kHz or its maximum, every channel,
    /// every input on the reference), as a host that vanished mid-run leaves it.
    pub already_streaming: bool,
    /// WRITE_COEFFICIENTS takes this long in wall time (at most 500 ms, docs/protocol.md
    /// §6.3) before its ACK, on byte-stream transports; requests received meanwhile wait and
    /// are answered in order afterwards.
    pub nvm_write_ms: Option<u64>,
    /// Protocol v2: the power goes after this many bytes of the model NVM (image slots and
    /// commit records) are programmed since power-up; the board then answers nothing until
    /// it is power-cycled (`SimDevice::power_cycle`), and boots whichever model is valid.
    pub power_cut_after_nvm_bytes: Option<u64>,
}

/// A temporary offset on every channel (a disturbance during one stage, say).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transient {
    /// First streamed sample affected (counted over the whole session, from 0).
    pub from_sample: u64,
    /// How many samples are affected.
    pub samples: u64,
    /// The offset added, V.
    pub offset_v: f64,
}

impl BlockSpec {
    /// Parses a block description; the error names the file's problem.
    pub fn from_toml(text: &str) -> Result<Self> {
        let spec: Self = toml::from_str(text)
            .map_err(|e| Error::new(ErrorKind::InvalidInput, format!("block description: {e}")))?;
        spec.validate()?;
        Ok(spec)
    }

    /// The description as TOML (what `from_toml` reads back).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks ranges that would make the simulation meaningless.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| {
            Err(Error::new(
                ErrorKind::InvalidInput,
                format!("block {}: {what}", self.serial),
            ))
        };
        if !(8..=32).contains(&self.adc.bits) {
            return bad(format!("adc.bits = {} (expected 8..=32)", self.adc.bits));
        }
        if !(self.adc.full_scale_v.is_finite() && self.adc.full_scale_v > 0.0) {
            return bad("adc.full_scale_v must be positive".into());
        }
        if self.channels.is_empty() || self.channels.len() > 32 {
            return bad(format!(
                "{} channels (expected 1..=32)",
                self.channels.len()
            ));
        }
        for ch in &self.channels {
            if ch.name.is_empty() || ch.name.len() > 32 || !ch.name.is_ascii() {
                return bad(format!(
                    "channel name {:?} must be 1-32 ASCII characters",
                    ch.name
                ));
            }
            if !(ch.noise_v >= 0.0 && ch.drift_v_per_sqrt_s >= 0.0) {
                return bad(format!("channel {}: noise and drift must be ≥ 0", ch.name));
            }
            if !(ch.bias_instability_v >= 0.0
                && ch.bias_instability_tau_min_s > 0.0
                && ch.bias_instability_tau_max_s >= ch.bias_instability_tau_min_s
                && ch.bias_instability_tau_max_s.is_finite()
                && ch.ramp_v_per_s.is_finite()
                && ch.ripple_amplitude_v >= 0.0
                && ch.ripple_hz.is_finite())
            {
                return bad(format!(
                    "channel {}: bias instability must be ≥ 0 with 0 < tau_min ≤ tau_max, \
                     ramp and ripple finite, ripple amplitude ≥ 0",
                    ch.name
                ));
            }
            if let SensorSpec::Accelerometer {
                axis, cross_axis, ..
            }
            | SensorSpec::Gyro {
                axis, cross_axis, ..
            } = &ch.sensor
            {
                if !cross_axis.iter().all(|c| c.is_finite()) {
                    return bad(format!(
                        "channel {}: sensor.cross_axis must be finite",
                        ch.name
                    ));
                }
                if cross_axis[axis.index()] != 0.0 {
                    return bad(format!(
                        "channel {}: sensor.cross_axis entry of its own axis {axis:?} must be 0 \
                         (the own-axis scale is scale_error_ppm)",
                        ch.name
                    ));
                }
            }
            if !(ch.adc_offset_v.is_finite()
                && ch.adc_gain_error.is_finite()
                && ch.adc_gain_error > -0.5)
            {
                return bad(format!(
                    "channel {}: offset/gain error out of range",
                    ch.name
                ));
            }
        }
        if let Some(name) = &self.faults.saturate_channel
            && !self.channels.iter().any(|c| &c.name == name)
        {
            return bad(format!(
                "faults.saturate_channel names unknown channel {name:?}"
            ));
        }
        if !crate::protocol::SUPPORTED_VERSIONS.contains(&self.protocol_version) {
            return bad(format!(
                "protocol_version = {}: the simulated firmware speaks 1 or 2",
                self.protocol_version
            ));
        }
        if let Some(ms) = self.faults.nvm_write_ms
            && ms > 500
        {
            return bad(format!(
                "faults.nvm_write_ms = {ms} (docs/protocol.md 6.3 allows at most 500)"
            ));
        }
        if let Err(what) = self.validate_thermal() {
            return bad(what);
        }
        // What the board says about itself must be an IDENTITY the host accepts
        // (docs/protocol.md): max_sample_rate_hz > 0, printable names, the payload limit.
        if let Err(e) = Response::Identity(self.identity()).validate() {
            return bad(format!("its IDENTITY would be refused: {}", e.reason));
        }
        Ok(())
    }

    /// The IDENTITY a board with this description sends.
    pub fn identity(&self) -> Identity {
        Identity {
            protocol_version: self.protocol_version,
            serial: self.serial.clone(),
            firmware_version: self.firmware_version.clone(),
            channel_count: self.channels.len().min(usize::from(u8::MAX)) as u8,
            adc_bits: self.adc.bits,
            adc_full_scale_v: self.adc.full_scale_v,
            max_sample_rate_hz: self.adc.max_sample_rate_hz,
            channel_names: self.channels.iter().map(|c| c.name.clone()).collect(),
            capabilities: if self.protocol_version >= 2 {
                vec![capability::MODEL_IMAGE, capability::COMPENSATED_OUTPUT]
            } else {
                Vec::new()
            },
        }
    }

    /// A block drawn within the datasheet ranges from `seed`: the same seed, the same block.
    pub fn random(seed: u64, serial: SerialNumber) -> Self {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x5EED_B10C);
        let mut uni = |lo: f64, hi: f64| rng.random_range(lo..hi);
        // The cross-axis terms come from a stream of their own, so every value drawn above
        // (and the block's other parameters) stays what it was before they were added.
        let mut cross_rng = StdRng::seed_from_u64(seed ^ 0xC0DE_A715);
        let mut cross = |own: Axis, half_width: f64| {
            let mut c = [0.0; 3];
            for axis in Axis::ALL {
                if axis != own {
                    c[axis.index()] = cross_rng.random_range(-half_width..half_width);
                }
            }
            c
        };
        let mut channels = Vec::with_capacity(8);
        for (name, axis) in [("ax", Axis::X), ("ay", Axis::Y), ("az", Axis::Z)] {
            let sensor = SensorSpec::Accelerometer {
                axis,
                bias_g: uni(-10e-3, 10e-3),
                scale_error_ppm: uni(-100.0, 100.0),
                v_per_g: 10.0 / 30.0,
                cross_axis: cross(axis, 1e-3),
            };
            channels.push((name, sensor));
        }
        for (name, axis) in [("gx", Axis::X), ("gy", Axis::Y), ("gz", Axis::Z)] {
            let sensor = SensorSpec::Gyro {
                axis,
                bias_deg_h: uni(-45.0, 45.0),
                g_sensitivity_deg_h_per_g: uni(-5.0, 5.0),
                scale_error_ppm: uni(-72_000.0, 72_000.0),
                v_per_deg_s: 10.0 / 60.0,
                cross_axis: cross(axis, 1e-3),
            };
            channels.push((name, sensor));
        }
        for name in ["t1", "t2"] {
            channels.push((
                name,
                SensorSpec::Temperature {
                    v_per_c: 0.01,
                    offset_v: 0.0,
                },
            ));
        }
        let channels = channels
            .into_iter()
            .map(|(name, sensor)| ChannelSpec {
                name: name.to_owned(),
                adc_offset_v: uni(-1e-3, 1e-3),
                adc_gain_error: uni(-2e-3, 2e-3),
                noise_v: uni(10e-6, 30e-6),
                drift_v_per_sqrt_s: 0.0,
                bias_instability_v: 0.0,
                bias_instability_tau_min_s: default_bi_tau_min_s(),
                bias_instability_tau_max_s: default_bi_tau_max_s(),
                ramp_v_per_s: 0.0,
                ripple_amplitude_v: 0.0,
                ripple_hz: default_ripple_hz(),
                sensor,
                thermal: ChannelThermal::default(),
            })
            .collect();
        // The reference source's true value scatters around its 10 V certificate value with
        // the certificate's standard uncertainty (20 µV, the default station configuration).
        let reference_error_v = Normal::new(0.0, 20e-6)
            .map(|n| n.sample(&mut rng))
            .unwrap_or(0.0);
        Self {
            serial,
            firmware_version: default_firmware(),
            protocol_version: default_protocol_version(),
            noise_seed: seed,
            adc: AdcSpec::default(),
            reference: ReferenceSourceSpec {
                true_v: 10.0 + reference_error_v,
                ripple_amplitude_v: 30e-6,
                ripple_hz: 50.0,
            },
            environment: Environment::default(),
            channels,
            faults: FaultSpec::default(),
            thermal: None,
        }
    }

    /// The true channel coefficients (what a perfect channel calibration would find).
    pub fn true_channel_coefficients(&self) -> Vec<ChannelCoefficients> {
        self.channels
            .iter()
            .map(|c| ChannelCoefficients {
                offset_v: c.adc_offset_v,
                gain: 1.0 + c.adc_gain_error,
            })
            .collect()
    }

    /// The sensor's output voltage with the block at rest, level, Z up, X north (before the
    /// ADC path); NaN for a channel that does not exist. Moving blocks: [`super::motion`].
    pub fn sensor_voltage_v(&self, channel: usize) -> f64 {
        let rest = super::motion::MotionState::at_rest(&self.environment);
        super::motion::sensor_voltage_v(self, channel, &rest).unwrap_or(f64::NAN)
    }
}

#[cfg(test)]
#[path = "block_tests.rs"]
mod tests;
