//! What a station should find when it calibrates the simulated block's sensors: the true
//! coefficients of the accelerometer and gyro triads, in the units a station works in.
//!
//! A station converts the sensor voltages (after its channel calibration) to SI units with
//! the nominal scales,
//!
//! ```text
//!     f_meas,i = v_i / v_per_g_i · g_unit                     m/s²
//!     ω_meas,i = v_i / v_per_deg_s_i · π/180                  rad/s
//! ```
//!
//! and fits the triad models (a, ω the true specific force and angular rate, block frame, SI)
//!
//! ```text
//!     f_meas = S·a + b_a
//!     ω_meas = M·ω + b_g + Gs·a
//! ```
//!
//! For the sensor model of [`super::motion`] (k_i scale error, c_ij cross-axis, G = 9.81
//! the simulation's g, G_i the g-sensitive drift) the truth is
//!
//! ```text
//!     S_ii = (1 + k_i)·g_unit/G      S_ij = c_ij·g_unit/G      b_a,i = bias_g,i·g_unit
//!     M_ii = 1 + k_i                 M_ij = c_ij               b_g,i = bias_deg_h,i·(π/180)/3600
//!     Gs_ii = G_i·(π/180)/3600 / G   Gs_ij = 0
//! ```
//!
//! ([`BlockSpec::sensor_truth`]). With g_unit = G, S is 1 + k on the diagonal.

use nalgebra::{Matrix3, Vector3};

use super::block::{Axis, BlockSpec, G_MPS2, SensorSpec};

/// The true coefficients of a simulated block's accelerometer and gyro triads (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct SensorTruth {
    /// The g a station's accelerometer conversion uses, m/s² (`g_unit` in the module docs).
    pub g_unit_mps2: f64,
    /// Channel index of the accelerometer on X, Y, Z.
    pub accel_channels: [usize; 3],
    /// Channel index of the gyro on X, Y, Z.
    pub gyro_channels: [usize; 3],
    /// Nominal output scale of the accelerometer on X, Y, Z, V/g.
    pub accel_v_per_g: [f64; 3],
    /// Nominal output scale of the gyro on X, Y, Z, V/(°/s).
    pub gyro_v_per_deg_s: [f64; 3],
    /// S: scale factors on the diagonal, cross-axis sensitivities off it (dimensionless).
    pub accel_scale_misalignment: Matrix3<f64>,
    /// b_a: accelerometer biases, m/s².
    pub accel_bias_mps2: Vector3<f64>,
    /// M: gyro scale factors on the diagonal, cross-axis sensitivities off it.
    pub gyro_scale_misalignment: Matrix3<f64>,
    /// b_g: gyro drifts independent of acceleration, rad/s.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// Gs: g-sensitive gyro drift, rad/s per m/s² (diagonal: each gyro senses only the
    /// specific force along its own axis).
    pub gyro_g_sensitivity_rad_s_per_mps2: Matrix3<f64>,
}

impl SensorTruth {
    /// What the accelerometer triad measures (S·a + b_a, m/s²) for a true specific force `a`.
    pub fn accel_measured_mps2(&self, a: &Vector3<f64>) -> Vector3<f64> {
        self.accel_scale_misalignment * a + self.accel_bias_mps2
    }

    /// What the gyro triad measures (M·ω + b_g + Gs·a, rad/s) for a true rate `w` and
    /// specific force `a`.
    pub fn gyro_measured_rad_s(&self, w: &Vector3<f64>, a: &Vector3<f64>) -> Vector3<f64> {
        self.gyro_scale_misalignment * w
            + self.gyro_bias_rad_s
            + self.gyro_g_sensitivity_rad_s_per_mps2 * a
    }
}

impl BlockSpec {
    /// The true triad coefficients for a station converting accelerometer volts with
    /// `g_unit_mps2` (module docs of [`super::truth`]); `None` unless the block has exactly
    /// one accelerometer and one gyro on each of X, Y, Z.
    pub fn sensor_truth(&self, g_unit_mps2: f64) -> Option<SensorTruth> {
        let mut accel: [Option<usize>; 3] = [None; 3];
        let mut gyro: [Option<usize>; 3] = [None; 3];
        for (i, ch) in self.channels.iter().enumerate() {
            let slot = match &ch.sensor {
                SensorSpec::Accelerometer { axis, .. } => &mut accel[axis.index()],
                SensorSpec::Gyro { axis, .. } => &mut gyro[axis.index()],
                SensorSpec::Temperature { .. } => continue,
            };
            if slot.replace(i).is_some() {
                return None;
            }
        }
        let accel_channels = [accel[0]?, accel[1]?, accel[2]?];
        let gyro_channels = [gyro[0]?, gyro[1]?, gyro[2]?];
        let deg_h = std::f64::consts::PI / 180.0 / 3600.0;
        let mut truth = SensorTruth {
            g_unit_mps2,
            accel_channels,
            gyro_channels,
            accel_v_per_g: [0.0; 3],
            gyro_v_per_deg_s: [0.0; 3],
            accel_scale_misalignment: Matrix3::zeros(),
            accel_bias_mps2: Vector3::zeros(),
            gyro_scale_misalignment: Matrix3::zeros(),
            gyro_bias_rad_s: Vector3::zeros(),
            gyro_g_sensitivity_rad_s_per_mps2: Matrix3::zeros(),
        };
        for axis in Axis::ALL {
            let i = axis.index();
            if let SensorSpec::Accelerometer {
                bias_g,
                scale_error_ppm,
                v_per_g,
                cross_axis,
                ..
            } = &self.channels[accel_channels[i]].sensor
            {
                truth.accel_v_per_g[i] = *v_per_g;
                truth.accel_bias_mps2[i] = bias_g * g_unit_mps2;
                for (j, &c) in cross_axis.iter().enumerate() {
                    let s = if j == i {
                        1.0 + scale_error_ppm * 1e-6
                    } else {
                        c
                    };
                    truth.accel_scale_misalignment[(i, j)] = s * g_unit_mps2 / G_MPS2;
                }
            }
            if let SensorSpec::Gyro {
                bias_deg_h,
                g_sensitivity_deg_h_per_g,
                scale_error_ppm,
                v_per_deg_s,
                cross_axis,
                ..
            } = &self.channels[gyro_channels[i]].sensor
            {
                truth.gyro_v_per_deg_s[i] = *v_per_deg_s;
                truth.gyro_bias_rad_s[i] = bias_deg_h * deg_h;
                truth.gyro_g_sensitivity_rad_s_per_mps2[(i, i)] =
                    g_sensitivity_deg_h_per_g * deg_h / G_MPS2;
                for (j, &c) in cross_axis.iter().enumerate() {
                    truth.gyro_scale_misalignment[(i, j)] = if j == i {
                        1.0 + scale_error_ppm * 1e-6
                    } else {
                        c
                    };
                }
            }
        }
        Some(truth)
    }
}

impl BlockSpec {
    /// The block model a station that calibrated this block perfectly would write into it
    /// (`docs/nvm.md`): the true channel set, the nominal axis scales and the true triads
    /// for `g_unit_mps2`, no thermal sections; `None` as for [`Self::sensor_truth`].
    pub fn truth_model(
        &self,
        g_unit_mps2: f64,
        metadata: crate::nvm::Metadata,
    ) -> Option<crate::nvm::BlockModel> {
        let truth = self.sensor_truth(g_unit_mps2)?;
        let mut axes = crate::nvm::AxisMap {
            channel: [0; 6],
            units_per_v: [0.0; 6],
        };
        for k in 0..3 {
            axes.channel[k] = u8::try_from(truth.accel_channels[k]).ok()?;
            axes.units_per_v[k] = truth.g_unit_mps2 / truth.accel_v_per_g[k];
            axes.channel[3 + k] = u8::try_from(truth.gyro_channels[k]).ok()?;
            axes.units_per_v[3 + k] = 1f64.to_radians() / truth.gyro_v_per_deg_s[k];
        }
        let m = |x: &Matrix3<f64>| std::array::from_fn(|i| std::array::from_fn(|j| x[(i, j)]));
        Some(crate::nvm::BlockModel {
            channels: self.true_channel_coefficients(),
            axes,
            accelerometers: Some(crate::nvm::AccelSection {
                bias_mps2: truth.accel_bias_mps2.into(),
                scale_misalignment: m(&truth.accel_scale_misalignment),
                pendulosity: None,
            }),
            gyros: Some(crate::nvm::GyroSection {
                bias_rad_s: truth.gyro_bias_rad_s.into(),
                scale_misalignment: m(&truth.gyro_scale_misalignment),
                g_sensitivity_rad_s_per_mps2: m(&truth.gyro_g_sensitivity_rad_s_per_mps2),
            }),
            thermal: Vec::new(),
            temperature_sensors: Vec::new(),
            metadata,
        })
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Rotation3;

    use super::*;
    use crate::SerialNumber;
    use crate::mock::motion::{MotionSite, MotionState, sensor_voltage_v};

    fn block(seed: u64) -> BlockSpec {
        BlockSpec::random(seed, SerialNumber::parse("TRUTH").unwrap())
    }

    /// A station's conversion of the sensor voltages (module docs), per triad.
    fn measured(
        spec: &BlockSpec,
        truth: &SensorTruth,
        state: &MotionState,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let mut f = Vector3::zeros();
        let mut w = Vector3::zeros();
        for i in 0..3 {
            let va = sensor_voltage_v(spec, truth.accel_channels[i], state).unwrap();
            f[i] = va / truth.accel_v_per_g[i] * truth.g_unit_mps2;
            let vg = sensor_voltage_v(spec, truth.gyro_channels[i], state).unwrap();
            w[i] = (vg / truth.gyro_v_per_deg_s[i]) * std::f64::consts::PI / 180.0;
        }
        (f, w)
    }

    fn assert_rel(what: &str, got: &Vector3<f64>, want: &Vector3<f64>, scale: f64) {
        for i in 0..3 {
            let err = (got[i] - want[i]).abs();
            assert!(
                err <= 1e-12 * scale.max(want[i].abs()),
                "{what}[{i}]: {got:?} vs {want:?} (err {err:e})"
            );
        }
    }

    fn states(site: &MotionSite) -> Vec<MotionState> {
        let mut out = Vec::new();
        for (roll, pitch, yaw) in [
            (0.0, 0.0, 0.0),
            (180.0, 0.0, 0.0),
            (90.0, 0.0, 0.0),
            (0.0, 90.0, 0.0),
            (0.0, -90.0, 30.0),
            (37.0, -12.0, 211.0),
        ] {
            let c = Rotation3::from_euler_angles(
                f64::to_radians(roll),
                f64::to_radians(pitch),
                f64::to_radians(yaw),
            );
            out.push(MotionState::resting(&c, site));
            out.push(MotionState::rotating_mean(
                &c,
                &Vector3::new(0.0, 0.0, 0.3),
                site,
            ));
            out.push(MotionState::rotating_mean(
                &c,
                &Vector3::new(-0.5, 0.2, 0.1),
                site,
            ));
        }
        out
    }

    #[test]
    fn converted_voltages_follow_the_truth_models() {
        for (seed, g_unit) in [(1, G_MPS2), (2, 9.80665), (3, 9.8155)] {
            let spec = block(seed);
            let truth = spec.sensor_truth(g_unit).unwrap();
            assert_eq!(truth.accel_channels, [0, 1, 2]);
            assert_eq!(truth.gyro_channels, [3, 4, 5]);
            let site = MotionSite {
                latitude_deg: 55.0,
                local_g_mps2: 9.8155,
            };
            for state in states(&site) {
                let a = state.specific_force_block_mps2;
                let w = state.angular_rate_block_rad_s;
                let (f_meas, w_meas) = measured(&spec, &truth, &state);
                // Relative to the size of the terms (a component near 0 has no scale).
                assert_rel("f", &f_meas, &truth.accel_measured_mps2(&a), g_unit);
                let w_scale = w.norm().max(1e-4);
                assert_rel("ω", &w_meas, &truth.gyro_measured_rad_s(&w, &a), w_scale);
            }
        }
    }

    #[test]
    fn the_cross_axis_terms_are_in_the_truth() {
        let spec = block(5);
        let t = spec.sensor_truth(G_MPS2).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let (s, m) = (
                    t.accel_scale_misalignment[(i, j)],
                    t.gyro_scale_misalignment[(i, j)],
                );
                if i == j {
                    assert!((s - 1.0).abs() <= 100e-6 + 1e-15);
                    assert!((m - 1.0).abs() <= 0.072 + 1e-15);
                } else {
                    assert!(s != 0.0 && s.abs() <= 1e-3, "S[{i}{j}] = {s}");
                    assert!(m != 0.0 && m.abs() <= 2e-3, "M[{i}{j}] = {m}");
                    assert_eq!(t.gyro_g_sensitivity_rad_s_per_mps2[(i, j)], 0.0);
                }
            }
        }
    }

    #[test]
    fn no_truth_without_one_sensor_per_axis() {
        let mut spec = block(6);
        assert!(spec.sensor_truth(G_MPS2).is_some());
        spec.channels.remove(4);
        assert!(spec.sensor_truth(G_MPS2).is_none());
        let mut spec = block(6);
        let extra = spec.channels[0].clone();
        spec.channels.push(extra);
        assert!(spec.sensor_truth(G_MPS2).is_none());
    }
}
