//! A ramp window's sensor estimates against the parameters' change through the window: the
//! bias of the window's fit, from a thermal model, so that the station can remove it.
//!
//! On a ramp the block's temperature moves through a window's sensor steps (at 0.5 °C/min a
//! 15-min window spans 7.5 °C). The steps run as a palindrome (A B … B A), so a parameter
//! changing *linearly in time* cancels between each step and its return; its curvature does
//! not: with p(T) = p(T_w) + p'·δ + ½p''·δ² over the window (δ = T_i − T_w at step i), every
//! step reads ½p''·δ_i² more, the outer steps most, and the fit turns that into an error of
//! the window's estimate that no u of it holds. On the simulated A-30/DNG-15 (a quadratic
//! scale-factor term of ≈ 0.5 ppm/°C², 30 °/s rate steps) that is tens of the gyro
//! estimate's u: a Birge ratio of 60 over the windows, measured.
//!
//! The fit of a window is linear in its readings (weighted least squares with the stated
//! u, `NoiseSource::Given`): F_w(y) = A_w·y. Fed the readings a model p(T) predicts at every
//! segment's own temperature, it returns what the window's estimate would be if the model
//! were the truth; the difference from the model at the window's index is the bias
//!
//! ```text
//!     δ_w = F_w({X_i·p(T_i)}) − p(T_w)                                               (W1)
//! ```
//!
//! X_i segment i's design (the sensor model's prediction of what the segment did: S·a + b
//! (+ χ) for the accelerometers, M·ω + b + G·a for the gyros, [`super::super::sensor`]).
//! p̂_w − δ_w is then the parameters at T_w to the model's accuracy: δ_w depends on the
//! model's curvature, which the whole range determines far better than one window, and
//! (W1) takes the linear part exactly too (a palindrome whose halves took different times,
//! an index a little off the window's centre in time). δ_w is affine in the model's
//! coefficients, so the station fits the model forward to the windows' own estimates
//! (p̂_w = p(T_w) + δ_w(c), [`super::corrected`], F1) instead of refitting corrected ones.

use nalgebra::{Matrix3, Vector3};

use crate::sensor::segments::{
    SegmentMean, SegmentUse, accel_observations, gyro_observations, true_rate_rad_per_s,
    true_specific_force_m_per_s2,
};
use crate::sensor::{
    AccelEstimate, AccelFitConfig, GyroEstimate, GyroFitConfig, SensorError, fit_accelerometers,
    fit_gyros,
};

/// A row-major 3×3 from `v[at..at + 9]`.
fn matrix(v: &[f64], at: usize) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| v[at + 3 * i + j])
}

fn vector(v: &[f64], at: usize) -> Vector3<f64> {
    Vector3::new(v[at], v[at + 1], v[at + 2])
}

fn check_lengths(
    what: &'static str,
    n: usize,
    got: usize,
    index: usize,
) -> Result<(), SensorError> {
    if n == got {
        Ok(())
    } else {
        Err(SensorError::InvalidObservation {
            what,
            index,
            quantity: "parameter vector",
            reason: "not as long as the estimate's parameters",
        })
    }
}

/// The window's segments with their readings replaced by `predict(segment, p(T_i))`, after
/// checking that there is one parameter vector per segment and that every vector (and
/// `centre`) has the estimate's `n` parameters.
fn synthetic(
    means: &[SegmentMean],
    params_at: &[Vec<f64>],
    centre: &[f64],
    n: usize,
    mut predict: impl FnMut(&mut SegmentMean, &[f64]),
) -> Result<Vec<SegmentMean>, SensorError> {
    check_lengths("window centre", n, centre.len(), 0)?;
    if params_at.len() != means.len() {
        return Err(SensorError::InvalidObservation {
            what: "window segments",
            index: params_at.len().min(means.len()),
            quantity: "parameter vectors",
            reason: "not one per segment",
        });
    }
    let mut out = means.to_vec();
    for (i, (m, p)) in out.iter_mut().zip(params_at).enumerate() {
        check_lengths("window segment", n, p.len(), i)?;
        predict(m, p);
    }
    Ok(out)
}

/// F_w(…) − centre, parameter by parameter.
fn minus(fitted: &[crate::sensor::Parameter], centre: &[f64]) -> Vec<f64> {
    fitted
        .iter()
        .zip(centre)
        .map(|(p, c)| p.value - c)
        .collect()
}

/// (W1) for the accelerometers: `template` the window's estimate (its model: pendulosity
/// or not), `means` its segments, `params_at` per segment the parameter vector p(T_i) in
/// the estimate's order (S row-major, b, then χ), `centre` p(T_w). Only static fit
/// segments count, as in the window's own fit.
///
/// Errors: a parameter vector of the wrong length or count (named by its segment), or the
/// fit's own.
pub fn accel_window_bias(
    template: &AccelEstimate,
    means: &[SegmentMean],
    params_at: &[Vec<f64>],
    centre: &[f64],
    cfg: &AccelFitConfig,
) -> Result<Vec<f64>, SensorError> {
    let synthetic = synthetic(
        means,
        params_at,
        centre,
        template.parameters.len(),
        |m, p| {
            let mut est = template.clone();
            est.scale_misalignment = matrix(p, 0);
            est.bias_m_per_s2 = vector(p, 9);
            if est.pendulosity_s2_per_m.is_some() {
                est.pendulosity_s2_per_m = Some(vector(p, 12));
            }
            let a = true_specific_force_m_per_s2(&m.spec, cfg.gravity_m_per_s2);
            m.mean_specific_force_m_per_s2 = est.predict_m_per_s2(&a);
        },
    )?;
    let fitted = fit_accelerometers(&accel_observations(&synthetic, SegmentUse::Fit), cfg)?;
    Ok(minus(&fitted.parameters, centre))
}

/// (W1) for the gyros: as [`accel_window_bias`], the parameter order M row-major, b, then G
/// (row-major 3×3, or its diagonal per axis); static and rate fit segments count. `g` is
/// the local gravity the segments' specific force is taken with, m/s².
pub fn gyro_window_bias(
    template: &GyroEstimate,
    means: &[SegmentMean],
    params_at: &[Vec<f64>],
    centre: &[f64],
    cfg: &GyroFitConfig,
    g_m_per_s2: f64,
) -> Result<Vec<f64>, SensorError> {
    let n = template.parameters.len();
    let synthetic = synthetic(means, params_at, centre, n, |m, p| {
        let g_matrix = if n >= 21 {
            matrix(p, 12)
        } else {
            Matrix3::from_diagonal(&vector(p, 12))
        };
        let w = true_rate_rad_per_s(&m.spec, &cfg.site);
        let a = true_specific_force_m_per_s2(&m.spec, g_m_per_s2);
        m.mean_rate_rad_per_s = matrix(p, 0) * w + vector(p, 9) + g_matrix * a;
    })?;
    let (statics, rates) = gyro_observations(&synthetic, SegmentUse::Fit);
    let fitted = fit_gyros(&statics, &rates, cfg)?;
    Ok(minus(&fitted.parameters, centre))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::segments::SegmentSpec;
    use crate::sensor::{
        AccelModel, GSensitivityModel, NoiseSource, STANDARD_GRAVITY_M_PER_S2, Site,
        orientation_from_gravity_dir, rate_table_segments, six_positions, twelve_positions,
    };
    use nalgebra::Rotation3;

    const G: f64 = STANDARD_GRAVITY_M_PER_S2;

    /// A window's segments as a palindrome (A B … B A) with their temperatures, the block
    /// going linearly through T_w − 3 … T_w + 3 °C in time (T_w = 0 here: δ = T).
    fn palindrome(specs: Vec<(Rotation3<f64>, Vector3<f64>)>) -> Vec<(SegmentSpec, f64)> {
        let all: Vec<_> = specs.iter().chain(specs.iter().rev()).copied().collect();
        let n = all.len();
        all.into_iter()
            .enumerate()
            .map(|(i, (c, w))| {
                let spec = SegmentSpec {
                    id: i as u32,
                    use_: SegmentUse::Fit,
                    c_block_from_ned: c,
                    table_rate_block_rad_per_s: w,
                };
                (spec, -3.0 + 6.0 * i as f64 / (n - 1) as f64)
            })
            .collect()
    }

    fn segment(spec: SegmentSpec, f: Vector3<f64>, w: Vector3<f64>) -> SegmentMean {
        SegmentMean {
            spec,
            samples: 2000,
            mean_specific_force_m_per_s2: f,
            sd_specific_force_m_per_s2: Vector3::repeat(1e-3),
            mean_rate_rad_per_s: w,
            sd_rate_rad_per_s: Vector3::repeat(1e-6),
            u_floor_specific_force_m_per_s2: Vector3::zeros(),
            u_floor_rate_rad_per_s: Vector3::zeros(),
            u_turns_rate_rad_per_s: Vector3::zeros(),
        }
    }

    /// The window's estimate less (W1) is the truth at T_w to 10⁻³ u, while the estimate
    /// itself is more than 5 u off somewhere (the curvature matters).
    fn check_corrected(parameters: &[crate::sensor::Parameter], centre: &[f64], bias: &[f64]) {
        let mut worst_raw: f64 = 0.0;
        for (k, p) in parameters.iter().enumerate() {
            worst_raw = worst_raw.max((p.value - centre[k]).abs() / p.u);
            let corrected = p.value - bias[k];
            assert!(
                (corrected - centre[k]).abs() < 1e-3 * p.u,
                "{}: corrected {corrected}, truth {}",
                p.name,
                centre[k]
            );
        }
        assert!(
            worst_raw > 5.0,
            "the curvature must matter here: {worst_raw} u"
        );
    }

    /// p(δ) = p0 + p1·δ + p2·δ², the curvature far above the window's u.
    fn curved(p0: &[f64], t_c: f64) -> Vec<f64> {
        p0.iter()
            .enumerate()
            .map(|(j, v)| {
                let slope = 1e-6 * (1.0 + j as f64);
                let curve = 4e-7 * (1.0 + (j % 5) as f64);
                v + slope * t_c + curve * t_c * t_c
            })
            .collect()
    }

    /// The window's own fit of noise-free readings of a curved truth is off p(T_w) by many
    /// u; (W1) of the truth is that offset: the corrected estimate is p(T_w) to rounding.
    #[test]
    fn the_accelerometer_windows_curvature_bias_is_what_w1_returns() {
        let specs = twelve_positions()
            .into_iter()
            .map(|c| (c, Vector3::zeros()))
            .collect();
        let window = palindrome(specs);
        let p0: Vec<f64> = [
            1.001, 2e-4, -1e-4, 3e-4, 0.999, 1e-4, -2e-4, 5e-5, 1.0005, 0.02, -0.01, 0.005, 1e-5,
            -2e-5, 3e-5,
        ]
        .to_vec();
        let truth: Vec<Vec<f64>> = window.iter().map(|(_, t)| curved(&p0, *t)).collect();
        // Readings f = S·a + b + χ_i·a_i·a_⊥(i), a = −g·down, written out here.
        let means: Vec<SegmentMean> = window
            .iter()
            .zip(&truth)
            .map(|((spec, _), p)| {
                let a = -G * spec.down_block();
                let s = Matrix3::from_fn(|i, j| p[3 * i + j]);
                let mut f = s * a + Vector3::new(p[9], p[10], p[11]);
                for (i, perp) in [1, 2, 0].into_iter().enumerate() {
                    f[i] += p[12 + i] * a[i] * a[perp];
                }
                segment(*spec, f, Vector3::zeros())
            })
            .collect();
        let cfg = AccelFitConfig {
            gravity_m_per_s2: G,
            model: AccelModel::PENDULOSITY_CYCLIC,
            noise: NoiseSource::Given,
        };
        let est = fit_accelerometers(&accel_observations(&means, SegmentUse::Fit), &cfg).unwrap();
        let centre = curved(&p0, 0.0);
        let bias = accel_window_bias(&est, &means, &truth, &centre, &cfg).unwrap();
        check_corrected(&est.parameters, &centre, &bias);
    }

    #[test]
    fn the_gyro_windows_curvature_bias_is_what_w1_returns() {
        let site = Site {
            latitude_deg: 48.0,
            height_m: 0.0,
        };
        let mut specs: Vec<_> = six_positions()
            .into_iter()
            .map(|c| (c, Vector3::zeros()))
            .collect();
        for r in rate_table_segments(&[30f64.to_radians()]) {
            let c = orientation_from_gravity_dir(&r.gravity_dir_block, 0.0).unwrap();
            specs.push((c, r.table_rate_block_rad_per_s));
        }
        let window = palindrome(specs);
        let mut p0 = vec![0.0; 21];
        for (j, v) in p0.iter_mut().enumerate() {
            *v = match j {
                0 | 4 | 8 => 1.0 + 1e-3 * j as f64,
                9..=11 => 1e-5,
                12..=20 => 1e-7,
                _ => 2e-4,
            };
        }
        let truth: Vec<Vec<f64>> = window.iter().map(|(_, t)| curved(&p0, *t)).collect();
        let means: Vec<SegmentMean> = window
            .iter()
            .zip(&truth)
            .map(|((spec, _), p)| {
                let w = true_rate_rad_per_s(spec, &site);
                let a = true_specific_force_m_per_s2(spec, G);
                let m = Matrix3::from_fn(|i, j| p[3 * i + j]);
                let g = Matrix3::from_fn(|i, j| p[12 + 3 * i + j]);
                let rate = m * w + Vector3::new(p[9], p[10], p[11]) + g * a;
                segment(*spec, -G * spec.down_block(), rate)
            })
            .collect();
        let cfg = GyroFitConfig {
            site,
            g_sensitivity: GSensitivityModel::Full,
            noise: NoiseSource::Given,
        };
        let (statics, rates) = gyro_observations(&means, SegmentUse::Fit);
        let est = fit_gyros(&statics, &rates, &cfg).unwrap();
        let centre = curved(&p0, 0.0);
        let bias = gyro_window_bias(&est, &means, &truth, &centre, &cfg, G).unwrap();
        check_corrected(&est.parameters, &centre, &bias);
        // A parameter vector of the wrong length is named, not a panic.
        let short = vec![vec![0.0; 20]; means.len()];
        assert!(gyro_window_bias(&est, &means, &short, &centre, &cfg, G).is_err());
    }
}
