//! The simulated block's thermal behaviour (off unless the description has `[thermal]`):
//! per-unit temperature coefficients of its sensors and ADC channels, and the temperatures
//! inside the block as it follows the air of a chamber ([`super::AirHandle`]).
//!
//! Temperatures (all °C, time in s of the block's simulated clock):
//!
//! ```text
//!     air        the attached AirHandle's air, or environment.temperature_c (constant)
//!     block'   = (air + self_heating_c − block)/tau_s         core; t1, the accelerometers
//!                                                             and the ADC board sit there
//!     t2'      = (block − t2)/t2_tau_s                        t2 and the gyros sit there
//!     accel_eff = play_h(block)      gyro_eff = play_h(t2)    (h = hysteresis_c)
//!     play_h(x): y ← clamp(y, x − h, x + h)                   (backlash of half-width h)
//! ```
//!
//! At power-up `block = t2 = initial_c` (default: the air then; the self-heating then builds
//! up with `tau_s`). On a ramp of the air at r °C/s the core lags the air by r·tau_s and
//! t2 lags the core by r·t2_tau_s. The play operator makes the sensor parameters follow a
//! temperature h below the true one while heating and h above it while cooling: crossing the
//! same temperature heating and cooling, a parameter differs by 2h times its slope.
//!
//! Sensor parameters at temperature T (ΔT = T − t0_c, T the effective temperature of the
//! accelerometers or gyros):
//!
//! ```text
//!     accelerometer: bias_g + bias_g_per_c·ΔT + bias_g_per_c2·ΔT²
//!                    scale_error_ppm + scale_ppm_per_c·ΔT + scale_ppm_per_c2·ΔT²
//!                    cross_axis + cross_axis_per_c·ΔT
//!     gyro:          bias_deg_h + bias_deg_h_per_c·ΔT + bias_deg_h_per_c2·ΔT²
//!                    scale_error_ppm, cross_axis as the accelerometer
//!     ADC channel:   offset = adc_offset_v + adc_offset_v_per_c·ΔT_board
//!                    gain   = 1 + adc_gain_error + adc_gain_per_c·ΔT_board   (board = core)
//!     temperature:   v = offset_v + v_per_c·T + quadratic_v_per_c2·(T − t0_c)²
//!                    (T = t2 for the channel named "t2", the core for any other)
//! ```
//!
//! The dynamics and the temperature-dependent sensor voltages are recomputed every
//! `update_interval_s` of simulated time (and on every change of motion), not per sample.

use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use super::block::{BlockSpec, ChannelSpec, SensorSpec};
use crate::board::ChannelCoefficients;

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_zero3(x: &[f64; 3]) -> bool {
    x.iter().all(|c| *c == 0.0)
}

/// The `[thermal]` section: the block's thermal dynamics and reference temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalSpec {
    /// Reference temperature T0 of every temperature coefficient, °C.
    pub t0_c: f64,
    /// Time constant of the block core following the air, s.
    pub tau_s: f64,
    /// Steady-state rise of the core above the air (self-heating), °C.
    pub self_heating_c: f64,
    /// Time constant of the t2 location following the core, s.
    pub t2_tau_s: f64,
    /// Half-width h of the play (backlash) operator on the temperature the accelerometer
    /// and gyro parameters follow, °C (0 = no hysteresis).
    pub hysteresis_c: f64,
    /// Core and t2 temperature at power-up, °C (default: the air then).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_c: Option<f64>,
    /// How often the temperatures and the temperature-dependent voltages are recomputed, s
    /// of simulated time.
    pub update_interval_s: f64,
}

impl Default for ThermalSpec {
    fn default() -> Self {
        Self {
            t0_c: 25.0,
            tau_s: 1800.0,
            self_heating_c: 1.5,
            t2_tau_s: 300.0,
            hysteresis_c: 0.05,
            initial_c: None,
            update_interval_s: 0.01,
        }
    }
}

/// A channel's temperature coefficients (`thermal = { ... }` on a channel; all 0 by
/// default). Keys of another sensor type must stay 0.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelThermal {
    /// ADC-path offset drift with the board temperature, V/°C (any channel).
    #[serde(skip_serializing_if = "is_zero")]
    pub adc_offset_v_per_c: f64,
    /// ADC-path gain drift with the board temperature, 1/°C (any channel).
    #[serde(skip_serializing_if = "is_zero")]
    pub adc_gain_per_c: f64,
    /// Accelerometer bias, linear term, g/°C.
    #[serde(skip_serializing_if = "is_zero")]
    pub bias_g_per_c: f64,
    /// Accelerometer bias, quadratic term, g/°C².
    #[serde(skip_serializing_if = "is_zero")]
    pub bias_g_per_c2: f64,
    /// Gyro drift, linear term, (°/h)/°C.
    #[serde(skip_serializing_if = "is_zero")]
    pub bias_deg_h_per_c: f64,
    /// Gyro drift, quadratic term, (°/h)/°C².
    #[serde(skip_serializing_if = "is_zero")]
    pub bias_deg_h_per_c2: f64,
    /// Scale-factor error, linear term, ppm/°C (accelerometer or gyro).
    #[serde(skip_serializing_if = "is_zero")]
    pub scale_ppm_per_c: f64,
    /// Scale-factor error, quadratic term, ppm/°C² (accelerometer or gyro).
    #[serde(skip_serializing_if = "is_zero")]
    pub scale_ppm_per_c2: f64,
    /// Cross-axis (misalignment) drift along block X, Y, Z, 1/°C (accelerometer or gyro;
    /// 0 on the own axis).
    #[serde(skip_serializing_if = "is_zero3")]
    pub cross_axis_per_c: [f64; 3],
    /// Temperature sensor nonlinearity: V/°C² times (T − t0_c)².
    #[serde(skip_serializing_if = "is_zero")]
    pub quadratic_v_per_c2: f64,
}

impl ChannelThermal {
    /// Whether every coefficient is 0 (the default, not written by `to_toml`).
    pub fn is_zero(&self) -> bool {
        *self == Self::default()
    }
}

/// The limits of the seeded thermal draw (U(−limit, limit) each), and the values of the
/// datasheet-maximum variant ([`BlockSpec::with_datasheet_max_thermal`]). Values with a
/// datasheet behind them say so; the others are plausible choices for the class of sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalLimits {
    /// A-30 bias temperature coefficient, g/°C (datasheet: 0.1·10⁻³).
    pub accel_bias_g_per_c: f64,
    /// Accelerometer bias quadratic term, g/°C² (chosen: 0.5·10⁻⁶).
    pub accel_bias_g_per_c2: f64,
    /// A-30 scale-factor temperature coefficient, ppm/°C (datasheet: < 100).
    pub accel_scale_ppm_per_c: f64,
    /// Accelerometer scale quadratic term, ppm/°C² (chosen: 0.5).
    pub accel_scale_ppm_per_c2: f64,
    /// Accelerometer cross-axis drift, 1/°C (chosen: 2·10⁻⁶, 2 µrad/°C).
    pub accel_cross_axis_per_c: f64,
    /// DNG-15 drift temperature coefficient, (°/h)/°C (chosen: 0.5; no datasheet value).
    pub gyro_bias_deg_h_per_c: f64,
    /// Gyro drift quadratic term, (°/h)/°C² (chosen: 0.01).
    pub gyro_bias_deg_h_per_c2: f64,
    /// Gyro scale temperature coefficient, ppm/°C (chosen: 200, torquer magnets).
    pub gyro_scale_ppm_per_c: f64,
    /// Gyro scale quadratic term, ppm/°C² (chosen: 1).
    pub gyro_scale_ppm_per_c2: f64,
    /// Gyro cross-axis drift, 1/°C (chosen: 2·10⁻⁶).
    pub gyro_cross_axis_per_c: f64,
    /// ADC offset drift, V/°C (chosen: 5 µV/°C).
    pub adc_offset_v_per_c: f64,
    /// ADC gain drift, 1/°C (chosen: 10 ppm/°C).
    pub adc_gain_per_c: f64,
    /// Temperature sensor scale spread, relative to the nominal v_per_c (chosen: 1 %).
    pub temperature_v_per_c_rel: f64,
    /// Temperature sensor offset spread, V (chosen: 10 mV, 1 °C at 10 mV/°C).
    pub temperature_offset_v: f64,
    /// Temperature sensor nonlinearity, V/°C² (chosen: 2 µV/°C², 0.25 °C at ±35 °C).
    pub temperature_quadratic_v_per_c2: f64,
}

/// The limits the seeded thermal draw stays within.
pub const THERMAL_LIMITS: ThermalLimits = ThermalLimits {
    accel_bias_g_per_c: 0.1e-3,
    accel_bias_g_per_c2: 0.5e-6,
    accel_scale_ppm_per_c: 100.0,
    accel_scale_ppm_per_c2: 0.5,
    accel_cross_axis_per_c: 2e-6,
    gyro_bias_deg_h_per_c: 0.5,
    gyro_bias_deg_h_per_c2: 0.01,
    gyro_scale_ppm_per_c: 200.0,
    gyro_scale_ppm_per_c2: 1.0,
    gyro_cross_axis_per_c: 2e-6,
    adc_offset_v_per_c: 5e-6,
    adc_gain_per_c: 10e-6,
    temperature_v_per_c_rel: 0.01,
    temperature_offset_v: 0.01,
    temperature_quadratic_v_per_c2: 2e-6,
};

/// Validation refuses a coefficient beyond this many times its [`THERMAL_LIMITS`] entry.
pub const ABSURD_FACTOR: f64 = 100.0;

/// The temperatures in and around the block at one simulated time, °C.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BlockTemperatures {
    /// Simulated time, s.
    pub time_s: f64,
    /// The air around the block.
    pub air_c: f64,
    /// The block core.
    pub block_c: f64,
    /// The ADC board (at the core).
    pub board_c: f64,
    /// The t1 sensor's location (the core).
    pub t1_c: f64,
    /// The t2 sensor's location (behind a second lag).
    pub t2_c: f64,
    /// The accelerometers' location (at t1).
    pub accel_c: f64,
    /// The gyros' location (at t2).
    pub gyro_c: f64,
    /// The temperature the accelerometer parameters follow (play operator on `accel_c`).
    pub accel_effective_c: f64,
    /// The temperature the gyro parameters follow (play operator on `gyro_c`).
    pub gyro_effective_c: f64,
}

impl BlockTemperatures {
    /// Everything at `block_c` (a block without thermal model) in air at `air_c`.
    pub fn uniform(time_s: f64, air_c: f64, block_c: f64) -> Self {
        Self {
            time_s,
            air_c,
            block_c,
            board_c: block_c,
            t1_c: block_c,
            t2_c: block_c,
            accel_c: block_c,
            gyro_c: block_c,
            accel_effective_c: block_c,
            gyro_effective_c: block_c,
        }
    }
}

/// A temperature sensor's true transfer, T °C → V.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemperatureTransfer {
    /// Scale, V/°C.
    pub v_per_c: f64,
    /// Output at 0 °C without the nonlinearity, V.
    pub offset_v: f64,
    /// Nonlinearity, V/°C², about `t0_c`.
    pub quadratic_v_per_c2: f64,
    /// Centre of the nonlinearity, °C.
    pub t0_c: f64,
}

impl TemperatureTransfer {
    /// The sensor's output at `temperature_c`, V.
    pub fn voltage_v(&self, temperature_c: f64) -> f64 {
        let d = temperature_c - self.t0_c;
        self.offset_v + self.v_per_c * temperature_c + self.quadratic_v_per_c2 * d * d
    }

    /// The temperature at which the sensor outputs `v`, °C (the root nearest the linear
    /// inverse; Newton's method).
    pub fn temperature_c(&self, v: f64) -> f64 {
        let mut t = (v - self.offset_v) / self.v_per_c;
        for _ in 0..8 {
            let slope = self.v_per_c + 2.0 * self.quadratic_v_per_c2 * (t - self.t0_c);
            t -= (self.voltage_v(t) - v) / slope;
        }
        t
    }
}

/// A cloneable view of a simulated device's temperatures at its latest sample
/// ([`super::SimDevice::thermal_probe`]), for a test or station that does not own the device.
#[derive(Debug, Clone)]
pub struct ThermalProbe {
    shared: Arc<Mutex<BlockTemperatures>>,
}

impl ThermalProbe {
    pub(crate) fn new(initial: BlockTemperatures) -> Self {
        Self {
            shared: Arc::new(Mutex::new(initial)),
        }
    }

    /// The temperatures the latest sample was generated with.
    pub fn latest(&self) -> BlockTemperatures {
        *self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub(crate) fn publish(&self, temperatures: BlockTemperatures) {
        *self.shared.lock().unwrap_or_else(|e| e.into_inner()) = temperatures;
    }
}

/// y(t0 + h) of y' = (u − y)/τ with u linear from u0 to u1 over h (exact for ramps).
fn lag(y0: f64, u0: f64, u1: f64, h: f64, tau: f64) -> f64 {
    let one_minus_a = -(-h / tau).exp_m1();
    (1.0 - one_minus_a) * y0 + one_minus_a * u0 + (u1 - u0) * (1.0 - tau / h * one_minus_a)
}

fn play(y: f64, x: f64, h: f64) -> f64 {
    y.clamp(x - h, x + h)
}

/// The running temperatures of a block with a thermal model.
#[derive(Debug, Clone)]
pub(crate) struct ThermalState {
    spec: ThermalSpec,
    time_s: f64,
    air_c: f64,
    block_c: f64,
    t2_c: f64,
    accel_eff_c: f64,
    gyro_eff_c: f64,
}

impl ThermalState {
    /// At power-up at `time_s` in air at `air_c`.
    pub(crate) fn new(spec: &ThermalSpec, time_s: f64, air_c: f64) -> Self {
        let start = spec.initial_c.unwrap_or(air_c);
        Self {
            spec: spec.clone(),
            time_s,
            air_c,
            block_c: start,
            t2_c: start,
            accel_eff_c: start,
            gyro_eff_c: start,
        }
    }

    /// Integrates to `time_s`, the air having moved linearly to `air_c`.
    pub(crate) fn advance(&mut self, time_s: f64, air_c: f64) {
        let h = time_s - self.time_s;
        if h > 0.0 {
            let sh = self.spec.self_heating_c;
            let b0 = self.block_c;
            self.block_c = lag(b0, self.air_c + sh, air_c + sh, h, self.spec.tau_s);
            self.t2_c = lag(self.t2_c, b0, self.block_c, h, self.spec.t2_tau_s);
            self.time_s = time_s;
        }
        self.air_c = air_c;
        let hw = self.spec.hysteresis_c;
        self.accel_eff_c = play(self.accel_eff_c, self.block_c, hw);
        self.gyro_eff_c = play(self.gyro_eff_c, self.t2_c, hw);
    }

    pub(crate) fn temperatures(&self) -> BlockTemperatures {
        BlockTemperatures {
            time_s: self.time_s,
            air_c: self.air_c,
            block_c: self.block_c,
            board_c: self.block_c,
            t1_c: self.block_c,
            t2_c: self.t2_c,
            accel_c: self.block_c,
            gyro_c: self.t2_c,
            accel_effective_c: self.accel_eff_c,
            gyro_effective_c: self.gyro_eff_c,
        }
    }
}

/// Whether a temperature channel sits at t2 (named "t2") rather than at the core.
fn at_t2(ch: &ChannelSpec) -> bool {
    ch.name == "t2"
}

/// The temperature a temperature-sensor channel reads (module docs).
pub(crate) fn sensor_location_c(ch: &ChannelSpec, t: &BlockTemperatures) -> f64 {
    if at_t2(ch) { t.t2_c } else { t.t1_c }
}

/// `ch`'s sensor with its parameters at temperatures `t` (temperature sensors unchanged:
/// their nonlinearity is in [`TemperatureTransfer`]).
pub fn sensor_at(ch: &ChannelSpec, thermal: &ThermalSpec, t: &BlockTemperatures) -> SensorSpec {
    let k = &ch.thermal;
    let shift3 = |c: &[f64; 3], d: f64| {
        let mut out = *c;
        for (o, p) in out.iter_mut().zip(k.cross_axis_per_c) {
            *o += p * d;
        }
        out
    };
    match &ch.sensor {
        SensorSpec::Accelerometer {
            axis,
            bias_g,
            scale_error_ppm,
            v_per_g,
            cross_axis,
        } => {
            let d = t.accel_effective_c - thermal.t0_c;
            SensorSpec::Accelerometer {
                axis: *axis,
                bias_g: bias_g + k.bias_g_per_c * d + k.bias_g_per_c2 * d * d,
                scale_error_ppm: scale_error_ppm
                    + k.scale_ppm_per_c * d
                    + k.scale_ppm_per_c2 * d * d,
                v_per_g: *v_per_g,
                cross_axis: shift3(cross_axis, d),
            }
        }
        SensorSpec::Gyro {
            axis,
            bias_deg_h,
            g_sensitivity_deg_h_per_g,
            scale_error_ppm,
            v_per_deg_s,
            cross_axis,
        } => {
            let d = t.gyro_effective_c - thermal.t0_c;
            SensorSpec::Gyro {
                axis: *axis,
                bias_deg_h: bias_deg_h + k.bias_deg_h_per_c * d + k.bias_deg_h_per_c2 * d * d,
                g_sensitivity_deg_h_per_g: *g_sensitivity_deg_h_per_g,
                scale_error_ppm: scale_error_ppm
                    + k.scale_ppm_per_c * d
                    + k.scale_ppm_per_c2 * d * d,
                v_per_deg_s: *v_per_deg_s,
                cross_axis: shift3(cross_axis, d),
            }
        }
        other => other.clone(),
    }
}

/// `ch`'s true ADC-path coefficients at board temperature `board_c`.
pub(crate) fn channel_coefficients_at(
    ch: &ChannelSpec,
    thermal: Option<&ThermalSpec>,
    board_c: f64,
) -> ChannelCoefficients {
    match thermal {
        None => ChannelCoefficients {
            offset_v: ch.adc_offset_v,
            gain: 1.0 + ch.adc_gain_error,
        },
        Some(th) => {
            let d = board_c - th.t0_c;
            ChannelCoefficients {
                offset_v: ch.adc_offset_v + ch.thermal.adc_offset_v_per_c * d,
                gain: 1.0 + ch.adc_gain_error + ch.thermal.adc_gain_per_c * d,
            }
        }
    }
}

/// The output voltage of channel `channel`'s sensor in motion state `state` at temperatures
/// `t`, for a block with a thermal model.
pub(crate) fn sensor_voltage_at_v(
    spec: &BlockSpec,
    thermal: &ThermalSpec,
    effective: &SensorSpec,
    channel: usize,
    state: &super::motion::MotionState,
    t: &BlockTemperatures,
) -> f64 {
    let ch = &spec.channels[channel];
    match ch.sensor {
        SensorSpec::Temperature { v_per_c, offset_v } => TemperatureTransfer {
            v_per_c,
            offset_v,
            quadratic_v_per_c2: ch.thermal.quadratic_v_per_c2,
            t0_c: thermal.t0_c,
        }
        .voltage_v(sensor_location_c(ch, t)),
        _ => super::motion::sensor_output_v(effective, spec.environment.temperature_c, state),
    }
}

#[cfg(test)]
#[path = "thermal_tests.rs"]
mod tests;
