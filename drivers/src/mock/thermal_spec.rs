//! The thermal side of a block description: the seeded and datasheet-maximum draws of its
//! temperature coefficients, the truth at given temperatures and the validation of the
//! `[thermal]` keys (the model itself: [`super::thermal`]).

use rand::prelude::*;

use super::block::{BlockSpec, SensorSpec};
use super::thermal::*;
use crate::board::ChannelCoefficients;

impl BlockSpec {
    /// This block with a `[thermal]` section (the defaults unless it has one) and
    /// temperature coefficients drawn from `seed` within [`THERMAL_LIMITS`]: U(−l, l) each,
    /// the temperature sensors' `v_per_c` scaled by 1 + U(−l, l), their `offset_v` shifted
    /// by U(−l, l). The same seed, the same coefficients; nothing else changes.
    pub fn with_random_thermal(self, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x7E4A_1C0F_0B1E_55ED);
        self.with_thermal_values(|limit| rng.random_range(-limit..limit))
    }

    /// This block with every temperature coefficient at its [`THERMAL_LIMITS`] value
    /// (positive), for the worst case a compensation must handle.
    pub fn with_datasheet_max_thermal(self) -> Self {
        self.with_thermal_values(|limit| limit)
    }

    fn with_thermal_values(mut self, mut value: impl FnMut(f64) -> f64) -> Self {
        let l = THERMAL_LIMITS;
        self.thermal.get_or_insert_with(ThermalSpec::default);
        for ch in &mut self.channels {
            let mut k = ChannelThermal {
                adc_offset_v_per_c: value(l.adc_offset_v_per_c),
                adc_gain_per_c: value(l.adc_gain_per_c),
                ..ChannelThermal::default()
            };
            let mut cross = |axis: super::block::Axis, limit: f64| {
                let mut c = [0.0; 3];
                for (j, slot) in c.iter_mut().enumerate() {
                    if j != axis.index() {
                        *slot = value(limit);
                    }
                }
                c
            };
            match &mut ch.sensor {
                SensorSpec::Accelerometer { axis, .. } => {
                    k.cross_axis_per_c = cross(*axis, l.accel_cross_axis_per_c);
                    k.bias_g_per_c = value(l.accel_bias_g_per_c);
                    k.bias_g_per_c2 = value(l.accel_bias_g_per_c2);
                    k.scale_ppm_per_c = value(l.accel_scale_ppm_per_c);
                    k.scale_ppm_per_c2 = value(l.accel_scale_ppm_per_c2);
                }
                SensorSpec::Gyro { axis, .. } => {
                    k.cross_axis_per_c = cross(*axis, l.gyro_cross_axis_per_c);
                    k.bias_deg_h_per_c = value(l.gyro_bias_deg_h_per_c);
                    k.bias_deg_h_per_c2 = value(l.gyro_bias_deg_h_per_c2);
                    k.scale_ppm_per_c = value(l.gyro_scale_ppm_per_c);
                    k.scale_ppm_per_c2 = value(l.gyro_scale_ppm_per_c2);
                }
                SensorSpec::Temperature { v_per_c, offset_v } => {
                    *v_per_c *= 1.0 + value(l.temperature_v_per_c_rel);
                    *offset_v += value(l.temperature_offset_v);
                    k.quadratic_v_per_c2 = value(l.temperature_quadratic_v_per_c2);
                }
            }
            ch.thermal = k;
        }
        self
    }

    /// The true triad coefficients ([`BlockSpec::sensor_truth`]) with the sensors at
    /// temperatures `t` (their effective temperatures); without `[thermal]` the same as
    /// `sensor_truth`.
    pub fn sensor_truth_at(
        &self,
        g_unit_mps2: f64,
        t: &BlockTemperatures,
    ) -> Option<super::truth::SensorTruth> {
        self.at_temperatures(t).sensor_truth(g_unit_mps2)
    }

    /// This block frozen at temperatures `t`: sensors and ADC paths with their parameters
    /// there, no `[thermal]` section (temperature sensors keep their linear transfer; their
    /// nonlinearity: [`BlockSpec::true_temperature_transfer`]).
    pub fn at_temperatures(&self, t: &BlockTemperatures) -> BlockSpec {
        let mut out = self.clone();
        let Some(thermal) = out.thermal.take() else {
            return out;
        };
        for ch in &mut out.channels {
            ch.sensor = sensor_at(ch, &thermal, t);
            let c = channel_coefficients_at(ch, Some(&thermal), t.board_c);
            ch.adc_offset_v = c.offset_v;
            ch.adc_gain_error = c.gain - 1.0;
            ch.thermal = ChannelThermal::default();
        }
        out
    }

    /// The true channel coefficients with the ADC board at `board_c` (without `[thermal]`:
    /// [`BlockSpec::true_channel_coefficients`]).
    pub fn true_channel_coefficients_at(&self, board_c: f64) -> Vec<ChannelCoefficients> {
        self.channels
            .iter()
            .map(|c| channel_coefficients_at(c, self.thermal.as_ref(), board_c))
            .collect()
    }

    /// The true transfer of the temperature sensor on `channel` (`None` for another sensor).
    pub fn true_temperature_transfer(&self, channel: usize) -> Option<TemperatureTransfer> {
        let ch = self.channels.get(channel)?;
        let SensorSpec::Temperature { v_per_c, offset_v } = ch.sensor else {
            return None;
        };
        Some(TemperatureTransfer {
            v_per_c,
            offset_v,
            quadratic_v_per_c2: ch.thermal.quadratic_v_per_c2,
            t0_c: self.thermal.as_ref().map_or(25.0, |t| t.t0_c),
        })
    }

    /// Checks the `[thermal]` section and the channels' `thermal` coefficients; the error
    /// names the key ([`BlockSpec::validate`] adds the block).
    pub(crate) fn validate_thermal(&self) -> std::result::Result<(), String> {
        let Some(th) = &self.thermal else {
            if let Some(ch) = self.channels.iter().find(|c| !c.thermal.is_zero()) {
                return Err(format!(
                    "channel {}: thermal coefficients need a [thermal] section",
                    ch.name
                ));
            }
            return Ok(());
        };
        let range = |key: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("thermal.{key} = {v} (expected {lo} ..= {hi})"))
            }
        };
        range("t0_c", th.t0_c, -100.0, 200.0)?;
        range("self_heating_c", th.self_heating_c, -50.0, 50.0)?;
        range("hysteresis_c", th.hysteresis_c, 0.0, 10.0)?;
        range("update_interval_s", th.update_interval_s, 1e-6, 1.0)?;
        if let Some(c) = th.initial_c {
            range("initial_c", c, -100.0, 200.0)?;
        }
        for (key, tau) in [("tau_s", th.tau_s), ("t2_tau_s", th.t2_tau_s)] {
            if !(tau.is_finite() && tau > 0.0 && tau <= 1e7) {
                return Err(format!("thermal.{key} = {tau} (expected 0 < τ ≤ 1e7 s)"));
            }
        }
        let l = THERMAL_LIMITS;
        for ch in &self.channels {
            let k = &ch.thermal;
            let (accel, gyro, temp) = match ch.sensor {
                SensorSpec::Accelerometer { .. } => (true, false, false),
                SensorSpec::Gyro { .. } => (false, true, false),
                SensorSpec::Temperature { v_per_c, offset_v } => {
                    if !(v_per_c.is_finite() && v_per_c != 0.0 && offset_v.is_finite()) {
                        return Err(format!(
                            "channel {}: sensor.v_per_c must be finite and non-zero, offset_v \
                             finite",
                            ch.name
                        ));
                    }
                    (false, false, true)
                }
            };
            let scale_limit = if gyro {
                (l.gyro_scale_ppm_per_c, l.gyro_scale_ppm_per_c2)
            } else {
                (l.accel_scale_ppm_per_c, l.accel_scale_ppm_per_c2)
            };
            let cross_limit = if gyro {
                l.gyro_cross_axis_per_c
            } else {
                l.accel_cross_axis_per_c
            };
            let keys = [
                (
                    "adc_offset_v_per_c",
                    k.adc_offset_v_per_c,
                    true,
                    l.adc_offset_v_per_c,
                ),
                ("adc_gain_per_c", k.adc_gain_per_c, true, l.adc_gain_per_c),
                ("bias_g_per_c", k.bias_g_per_c, accel, l.accel_bias_g_per_c),
                (
                    "bias_g_per_c2",
                    k.bias_g_per_c2,
                    accel,
                    l.accel_bias_g_per_c2,
                ),
                (
                    "bias_deg_h_per_c",
                    k.bias_deg_h_per_c,
                    gyro,
                    l.gyro_bias_deg_h_per_c,
                ),
                (
                    "bias_deg_h_per_c2",
                    k.bias_deg_h_per_c2,
                    gyro,
                    l.gyro_bias_deg_h_per_c2,
                ),
                (
                    "scale_ppm_per_c",
                    k.scale_ppm_per_c,
                    accel || gyro,
                    scale_limit.0,
                ),
                (
                    "scale_ppm_per_c2",
                    k.scale_ppm_per_c2,
                    accel || gyro,
                    scale_limit.1,
                ),
                (
                    "cross_axis_per_c",
                    k.cross_axis_per_c[0],
                    accel || gyro,
                    cross_limit,
                ),
                (
                    "cross_axis_per_c",
                    k.cross_axis_per_c[1],
                    accel || gyro,
                    cross_limit,
                ),
                (
                    "cross_axis_per_c",
                    k.cross_axis_per_c[2],
                    accel || gyro,
                    cross_limit,
                ),
                (
                    "quadratic_v_per_c2",
                    k.quadratic_v_per_c2,
                    temp,
                    l.temperature_quadratic_v_per_c2,
                ),
            ];
            for (key, v, applies, limit) in keys {
                if !applies && v != 0.0 {
                    return Err(format!(
                        "channel {}: thermal.{key} does not apply to its sensor (must be 0)",
                        ch.name
                    ));
                }
                let max = ABSURD_FACTOR * limit;
                if !(v.is_finite() && v.abs() <= max) {
                    return Err(format!(
                        "channel {}: thermal.{key} = {v} (expected |x| ≤ {max:e}, {ABSURD_FACTOR}× \
                         the seeded draw's limit)",
                        ch.name
                    ));
                }
            }
            if let SensorSpec::Accelerometer { axis, .. } | SensorSpec::Gyro { axis, .. } =
                ch.sensor
                && k.cross_axis_per_c[axis.index()] != 0.0
            {
                return Err(format!(
                    "channel {}: thermal.cross_axis_per_c entry of its own axis {axis:?} must be 0",
                    ch.name
                ));
            }
        }
        Ok(())
    }
}
