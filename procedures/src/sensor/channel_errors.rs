//! The uncertainty the ADC channel calibration adds to the sensor-level estimates.
//!
//! A sensor reading comes through its ADC channel, corrected with the channel's offset o and
//! gain g (method notes §3): r = (v − o)/g · c, c the nominal sensor scale (e.g. g₀/(V/g)).
//! The channel coefficients are known only to u(o), u(g); an error δo, δg (relative) makes
//! every reading of that axis r̂ ≈ r·(1 − δg) − c·δo/g. Since the sensor model is linear in
//! its parameters, the fitted parameters of row i (all that multiply or add to reading i:
//! S_i·, b_i, χ_i for the accelerometers; M_i·, b_i, G_i· for the gyros) become
//!
//! ```text
//!     p̂_i ≈ p_i·(1 − δg_i) − e_b·c_i·δo_i/g_i          (e_b: the unit vector of b_i)
//! ```
//!
//! so the covariance gains  Cov(p_i, p_j) += p_i·p_jᵀ·Cov(δg_i, δg_j) + [i = j]·e_b·e_bᵀ·u_i²
//! with u_i = c_i·u(o_i)/g_i. Cov(δg_i, δg_j) for i ≠ j is the part of the gains' uncertainty
//! they share — the reference standard's certificate, (u_ref/U_ref)² — which is why the
//! diagonal scale factors of one triad are correlated.
//!
//! These errors are the same in every position, so they do not show in the fit's residuals;
//! without this term the reported uncertainty of a scale factor would ignore the 2 ppm of the
//! reference certificate.

use nalgebra::{DMatrix, DVector, Matrix3};

use super::Parameter;
use super::accel::AccelEstimate;
use super::gyro::{GSensitivityModel, GyroEstimate};

/// The channel calibration's uncertainty behind the three axes of one triad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelUncertainty {
    /// Standard uncertainty of each axis's reading from its channel's offset, in the
    /// reading's unit (m/s² or rad/s): c_i·u(o_i)/g_i.
    pub u_offset_reading: [f64; 3],
    /// Covariance of the channels' relative gain errors (diagonal u(g_i)²/g_i², off the
    /// diagonal the shared (u_ref/U_ref)²).
    pub gain_covariance: Matrix3<f64>,
}

impl ChannelUncertainty {
    /// From the channels' offset uncertainty (V), gains and gain uncertainties, the nominal
    /// scale c_i (reading unit per V) and the reference's relative uncertainty.
    pub fn from_channels(
        u_offset_v: [f64; 3],
        gain: [f64; 3],
        u_gain: [f64; 3],
        reading_per_v: [f64; 3],
        u_reference_rel: f64,
    ) -> Self {
        let shared = u_reference_rel * u_reference_rel;
        Self {
            u_offset_reading: std::array::from_fn(|i| reading_per_v[i] * u_offset_v[i] / gain[i]),
            gain_covariance: Matrix3::from_fn(|i, j| {
                if i == j {
                    (u_gain[i] / gain[i]).powi(2)
                } else {
                    shared
                }
            }),
        }
    }
}

/// Adds the channel terms to an accelerometer estimate's covariance and uncertainties.
pub fn add_to_accel(est: &mut AccelEstimate, channels: &ChannelUncertainty) {
    let chi = est.parameters.len() >= 15;
    let rows: [Vec<usize>; 3] = std::array::from_fn(|i| {
        let mut r = vec![3 * i, 3 * i + 1, 3 * i + 2, 9 + i];
        if chi {
            r.push(12 + i);
        }
        r
    });
    add(
        &mut est.covariance,
        &mut est.parameters,
        &rows,
        [9, 10, 11],
        channels,
    );
}

/// Adds the channel terms to a gyro estimate's covariance and uncertainties.
pub fn add_to_gyro(est: &mut GyroEstimate, channels: &ChannelUncertainty) {
    let model = est.g_sensitivity_model;
    let rows: [Vec<usize>; 3] = std::array::from_fn(|i| {
        let mut r = vec![3 * i, 3 * i + 1, 3 * i + 2, 9 + i];
        match model {
            GSensitivityModel::Full => r.extend([12 + 3 * i, 13 + 3 * i, 14 + 3 * i]),
            GSensitivityModel::PerAxis => r.push(12 + i),
        }
        r
    });
    add(
        &mut est.covariance,
        &mut est.parameters,
        &rows,
        [9, 10, 11],
        channels,
    );
}

/// The covariance [`add_to_accel`] adds to an accelerometer estimate of parameter values
/// `values` (S row-major, b, χ): what the channel calibration contributes. A compensated
/// output through the same channel set does not carry it (the fit absorbed the channels'
/// errors), so an acceptance test subtracts it from the stored covariance.
pub fn accel_channel_share(values: &[f64], channels: &ChannelUncertainty) -> DMatrix<f64> {
    let chi = values.len() >= 15;
    let rows: [Vec<usize>; 3] = std::array::from_fn(|i| {
        let mut r = vec![3 * i, 3 * i + 1, 3 * i + 2, 9 + i];
        if chi {
            r.push(12 + i);
        }
        r
    });
    share(values, &rows, [9, 10, 11], channels)
}

/// The covariance [`add_to_gyro`] adds to a gyro estimate of parameter values `values` (M, b,
/// G per axis (15) or full (21)), as [`accel_channel_share`].
pub fn gyro_channel_share(values: &[f64], channels: &ChannelUncertainty) -> DMatrix<f64> {
    let full = values.len() >= 21;
    let rows: [Vec<usize>; 3] = std::array::from_fn(|i| {
        let mut r = vec![3 * i, 3 * i + 1, 3 * i + 2, 9 + i];
        if full {
            r.extend([12 + 3 * i, 13 + 3 * i, 14 + 3 * i]);
        } else {
            r.push(12 + i);
        }
        r
    });
    share(values, &rows, [9, 10, 11], channels)
}

/// Σᵢⱼ pᵢ·pⱼᵀ·Cov(δgᵢ, δgⱼ) + Σᵢ e_b·e_bᵀ·uᵢ² (module docs).
fn share(
    values: &[f64],
    rows: &[Vec<usize>; 3],
    bias: [usize; 3],
    channels: &ChannelUncertainty,
) -> DMatrix<f64> {
    let n = values.len();
    let mut out = DMatrix::zeros(n, n);
    let p: Vec<DVector<f64>> = (0..3)
        .map(|i| {
            let mut v = DVector::zeros(n);
            for &k in rows[i].iter().filter(|&&k| k < n) {
                v[k] = values[k];
            }
            v
        })
        .collect();
    for i in 0..3 {
        for j in 0..3 {
            out += &p[i] * p[j].transpose() * channels.gain_covariance[(i, j)];
        }
        if bias[i] < n {
            let u = channels.u_offset_reading[i];
            out[(bias[i], bias[i])] += u * u;
        }
    }
    out
}

fn add(
    covariance: &mut DMatrix<f64>,
    parameters: &mut [Parameter],
    rows: &[Vec<usize>; 3],
    bias: [usize; 3],
    channels: &ChannelUncertainty,
) {
    let values: Vec<f64> = parameters.iter().map(|p| p.value).collect();
    *covariance += share(&values, rows, bias, channels);
    for (k, param) in parameters.iter_mut().enumerate() {
        param.u = covariance[(k, k)].max(0.0).sqrt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::earth::gravity_dir_block;
    use crate::sensor::{
        AccelFitConfig, AccelModel, AccelObservation, NoiseSource, Site, fit_accelerometers,
        six_positions,
    };
    use nalgebra::Vector3;

    /// Monte Carlo: channel offset and gain errors drawn per trial with the stated
    /// uncertainties, no noise otherwise; the added covariance must explain the scatter of
    /// the estimates.
    #[test]
    fn added_covariance_matches_the_scatter_of_channel_errors() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let g = Site::default().gravity_m_per_s2().unwrap();
        let s_true = Matrix3::new(1.0002, 3e-4, 0.0, -2e-4, 0.9998, 1e-4, 0.0, 0.0, 1.0001);
        let b_true = Vector3::new(0.05, -0.03, 0.02);
        let (u_o, u_g, u_ref) = (3e-4, 5e-6, 2e-6);
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut gauss = move || -> f64 { StandardNormal.sample(&mut rng) };
        let trials = 4000;
        let mut sum_z2 = [0.0; 12];
        for _ in 0..trials {
            let shared = u_ref * gauss();
            let own = (u_g * u_g - u_ref * u_ref).sqrt();
            let dg: [f64; 3] = std::array::from_fn(|_| shared + own * gauss());
            let dob: [f64; 3] = std::array::from_fn(|_| u_o * gauss());
            let obs: Vec<_> = six_positions()
                .iter()
                .map(|c| {
                    let a = -g * gravity_dir_block(c);
                    let f = s_true * a + b_true;
                    AccelObservation {
                        gravity_dir_block: gravity_dir_block(c),
                        mean_specific_force_m_per_s2: Vector3::from_fn(|i, _| {
                            f[i] * (1.0 - dg[i]) - dob[i]
                        }),
                        u_mean_m_per_s2: Vector3::repeat(1e-12),
                    }
                })
                .collect();
            let mut est = fit_accelerometers(
                &obs,
                &AccelFitConfig {
                    gravity_m_per_s2: g,
                    model: AccelModel::Linear,
                    noise: NoiseSource::Given,
                },
            )
            .unwrap();
            add_to_accel(
                &mut est,
                &ChannelUncertainty {
                    u_offset_reading: [u_o; 3],
                    gain_covariance: Matrix3::from_fn(|i, j| {
                        if i == j { u_g * u_g } else { u_ref * u_ref }
                    }),
                },
            );
            for k in 0..12 {
                let truth = if k < 9 {
                    s_true[(k / 3, k % 3)]
                } else {
                    b_true[k - 9]
                };
                let z = (est.parameters[k].value - truth) / est.parameters[k].u;
                sum_z2[k] += z * z;
            }
        }
        for (k, s) in sum_z2.iter().enumerate() {
            let off_diagonal_s = k < 9 && k % 4 != 0;
            if off_diagonal_s && s_true[(k / 3, k % 3)] == 0.0 {
                continue; // exactly zero truth and zero error: z is 0/0-ish noise
            }
            let mean = s / trials as f64;
            assert!(
                (0.85..1.15).contains(&mean),
                "parameter {k}: mean z² {mean}"
            );
        }
    }
}
