//! Static detection: is a step that should be static really static, and is the right face up?
//!
//! A static step's per-sample scatter is the sensor noise alone. With σᵢ the per-sample
//! standard deviation of axis i measured at rest (the noise reference, e.g. a pilot or the
//! datasheet) and s²ᵢ the sample variance of n samples in the step, s²ᵢ/σᵢ² is F-distributed
//! with (n − 1, ν_ref) degrees of freedom when the block is still (χ²/(n − 1) when σᵢ is known
//! exactly, ν_ref = ∞); motion (vibration, a hand on the block, a table still ramping)
//! adds variance. The step is declared moving when the ratio exceeds its (1 − α) quantile on
//! any of the six axes, and the threshold is reported in the same variance ratio s²/σ² so an
//! operator can read it. On a rate step s² is the residual after the expected signal of a
//! turning table, with its own degrees of freedom (`super::turning`).
//!
//! The orientation check compares the measured mean specific force with the expected one,
//! a = −g·gravity_dir_block (see [`super`]); beyond `max_tilt_deg` the step names the face
//! that is up instead of the one that should be.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::AXIS_NAMES;
use super::turning::Scatter;
use crate::stats::f_quantile;

/// Thresholds of the static checks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StillnessConfig {
    /// False-alarm probability per axis and step of the motion test (α).
    pub significance: f64,
    /// Largest angle between measured and expected specific force, degrees.
    pub max_tilt_deg: f64,
}

impl Default for StillnessConfig {
    fn default() -> Self {
        Self {
            significance: 1e-4,
            max_tilt_deg: 10.0,
        }
    }
}

/// What the motion test found on one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Stillness {
    /// Every axis scatters like noise.
    Still,
    /// An axis scatters more than noise allows; the worst one is named.
    Moving {
        /// Sensor axis: "accel x" … "gyro z".
        axis: String,
        /// Its variance ratio s²/σ².
        variance_ratio: f64,
        /// The largest ratio still accepted as static.
        threshold: f64,
    },
}

/// A measured orientation that is not the expected one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "wrong orientation: expected {expected}, but the block rests with {measured} ({angle_deg:.1}° off)"
)]
pub struct OrientationMismatch {
    /// The face that should be up, e.g. "+Z up".
    pub expected: String,
    /// The face the measured specific force says is up.
    pub measured: String,
    /// Angle between measured and expected specific force, degrees.
    pub angle_deg: f64,
}

/// The face that is up when the specific force (which points up) is `f_block`: the block axis
/// closest to it, e.g. "+Z up" or "−X up"; "no face up" for a zero vector.
pub fn face_up(f_block: &Vector3<f64>) -> String {
    let Some((axis, value)) = f_block
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
    else {
        return "no face up".into();
    };
    if *value == 0.0 || !value.is_finite() {
        return "no face up".into();
    }
    let sign = if *value > 0.0 { '+' } else { '−' };
    format!("{sign}{} up", AXIS_NAMES[axis].to_uppercase())
}

/// Motion test over six axes (accel x y z, gyro x y z): `steps[i]` is the step's scatter
/// of axis i (the raw sample variance with n − 1 degrees of freedom on a static step, the
/// residual after the expected signal with n − 3 on a rate step:
/// `super::segments::SegmentAccumulator::scatter`), `noise_sd[i]` the per-sample noise σᵢ
/// at rest, estimated with `noise_dof[i]` degrees of freedom (∞ if known exactly, e.g.
/// from a datasheet).
///
/// The reference is itself an estimate: the ratio s²/σ̂² of two independent variance
/// estimates is F-distributed with (dof of the step, dof of the reference), so the threshold
/// is the F quantile ([`crate::stats::f_quantile`]). Treating σ̂ as exact (the χ² threshold)
/// makes a long step's test far stricter than α: a 36 000-sample rate step against a
/// reference from ten 2 000-sample static steps has its χ² threshold at 1.037 while σ̂²
/// alone scatters by ≈ 1.5 %, a false alarm in about one step in 150 per axis.
///
/// Axes with less than 1 degree of freedom or a non-positive σ are not tested.
pub fn detect_motion(
    steps: &[Scatter; 6],
    noise_sd: &[f64; 6],
    noise_dof: &[f64; 6],
    config: &StillnessConfig,
) -> Stillness {
    let mut worst: Option<(usize, f64, f64)> = None;
    for (i, (scatter, &sigma)) in steps.iter().zip(noise_sd).enumerate() {
        let dof = scatter.dof;
        if dof < 1.0
            || !(sigma > 0.0 && sigma.is_finite())
            || noise_dof[i].is_nan()
            || noise_dof[i] < 1.0
        {
            continue;
        }
        let ratio = scatter.variance / (sigma * sigma);
        let threshold = f_quantile(1.0 - config.significance, dof, noise_dof[i]);
        if ratio > threshold && worst.is_none_or(|(_, r, t)| ratio / threshold > r / t) {
            worst = Some((i, ratio, threshold));
        }
    }
    match worst {
        None => Stillness::Still,
        Some((i, variance_ratio, threshold)) => Stillness::Moving {
            axis: format!(
                "{} {}",
                if i < 3 { "accel" } else { "gyro" },
                AXIS_NAMES[i % 3]
            ),
            variance_ratio,
            threshold,
        },
    }
}

/// Checks that the measured mean specific force points where the expected position says.
pub fn check_orientation(
    mean_specific_force_block_m_per_s2: &Vector3<f64>,
    gravity_dir_block: &Vector3<f64>,
    config: &StillnessConfig,
) -> Result<(), OrientationMismatch> {
    let expected = -gravity_dir_block;
    let measured = mean_specific_force_block_m_per_s2;
    let norms = expected.norm() * measured.norm();
    let angle_deg = if norms > 0.0 && norms.is_finite() {
        (expected.dot(measured) / norms)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    } else {
        180.0
    };
    if angle_deg <= config.max_tilt_deg {
        Ok(())
    } else {
        Err(OrientationMismatch {
            expected: face_up(&expected),
            measured: face_up(measured),
            angle_deg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::RunningStats;

    /// A deterministic pseudo-normal sequence (sum of 12 uniforms − 6) from a small LCG.
    fn noise(seed: u64, n: usize, sd: f64) -> Vec<f64> {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| sd * ((0..12).map(|_| uniform()).sum::<f64>() - 6.0))
            .collect()
    }

    fn stats(xs: &[f64]) -> Scatter {
        let mut s = RunningStats::new();
        xs.iter().for_each(|&x| s.push(x));
        Scatter::of(&s)
    }

    #[test]
    fn noise_alone_is_still_and_vibration_is_named() {
        let sd = [1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6];
        let mut false_alarms = 0;
        for seed in 0..300u64 {
            let axes: [Scatter; 6] =
                std::array::from_fn(|i| stats(&noise(seed * 6 + i as u64, 500, sd[i])));
            if detect_motion(&axes, &sd, &[f64::INFINITY; 6], &StillnessConfig::default())
                != Stillness::Still
            {
                false_alarms += 1;
            }
        }
        // α = 1e-4 per axis, 6 axes, 300 steps: expected 0.18 false alarms.
        assert!(
            false_alarms <= 2,
            "{false_alarms} false alarms in 300 still steps"
        );

        // A 30 % larger scatter on gyro y (someone touching the block) over 500 samples.
        let mut axes: [Scatter; 6] =
            std::array::from_fn(|i| stats(&noise(7 + i as u64, 500, sd[i])));
        axes[4] = stats(&noise(99, 500, 1.3e-6));
        let Stillness::Moving {
            axis,
            variance_ratio,
            threshold,
        } = detect_motion(&axes, &sd, &[f64::INFINITY; 6], &StillnessConfig::default())
        else {
            panic!("vibration not detected")
        };
        assert_eq!(axis, "gyro y");
        assert!(
            variance_ratio > threshold && threshold > 1.0,
            "{variance_ratio} {threshold}"
        );
    }

    #[test]
    fn too_few_samples_or_unknown_noise_are_not_tested() {
        let axes: [Scatter; 6] = std::array::from_fn(|_| stats(&[1.0]));
        assert_eq!(
            detect_motion(
                &axes,
                &[1.0; 6],
                &[f64::INFINITY; 6],
                &StillnessConfig::default()
            ),
            Stillness::Still
        );
        let axes: [Scatter; 6] = std::array::from_fn(|_| stats(&[1.0, 5.0, 9.0]));
        assert_eq!(
            detect_motion(
                &axes,
                &[0.0; 6],
                &[f64::INFINITY; 6],
                &StillnessConfig::default()
            ),
            Stillness::Still
        );
    }

    #[test]
    fn wrong_face_up_is_named() {
        let cfg = StillnessConfig::default();
        let g = 9.81;
        // Expected +Z up (gravity along −Z of the block); measured +Z up with a 3° tilt: fine.
        let tilt = 3f64.to_radians();
        let f = Vector3::new(g * tilt.sin(), 0.0, g * tilt.cos());
        assert!(check_orientation(&f, &Vector3::new(0.0, 0.0, -1.0), &cfg).is_ok());
        // The operator put −Y up instead.
        let err = check_orientation(
            &Vector3::new(0.0, -g, 0.0),
            &Vector3::new(0.0, 0.0, -1.0),
            &cfg,
        )
        .unwrap_err();
        assert_eq!(
            (err.expected.as_str(), err.measured.as_str()),
            ("+Z up", "−Y up")
        );
        assert!((err.angle_deg - 90.0).abs() < 1e-9);
        assert!(err.to_string().contains("expected +Z up") && err.to_string().contains("−Y up"));
        // A dead accelerometer (zero reading) is not any face.
        let err =
            check_orientation(&Vector3::zeros(), &Vector3::new(1.0, 0.0, 0.0), &cfg).unwrap_err();
        assert_eq!(err.measured, "no face up");
    }
}
