//! Cycle planning: sizes N, the cycles per stage, from a pilot zero-input acquisition.
//!
//! The thesis chose N by experiment; strapcal computes it from the measured noise so that the
//! offset's Type A uncertainty after all K stages meets a target. The pilot is a short stage
//! with the inputs shorted, recorded with the same M as the calibration stages.

use serde::{Deserialize, Serialize};

use crate::cycles::StageData;
use crate::error::{ProcedureError, Result};

/// Relative tolerance of the comparisons in [`plan_cycles`] (floating-point rounding only).
const RELATIVE_SLACK: f64 = 1e-9;

/// What the cycle plan aims for and within which bounds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CyclePlanConfig {
    /// Target standard uncertainty of the combined offset, volts (finite, > 0).
    pub target_offset_u_v: f64,
    /// Fewest cycles per stage (≥ 2, so each stage has a Type A uncertainty).
    pub min_cycles: usize,
    /// Most cycles per stage (≥ `min_cycles`), bounding the calibration time.
    pub max_cycles: usize,
    /// K, the number of zero + full-scale stage pairs (≥ 1).
    pub stages: usize,
}

impl CyclePlanConfig {
    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason| Err(ProcedureError::InvalidArgument { field, reason });
        if !(self.target_offset_u_v.is_finite() && self.target_offset_u_v > 0.0) {
            return bad("target_offset_u_v", "must be finite and positive");
        }
        if self.min_cycles < 2 {
            return bad("min_cycles", "must be at least 2");
        }
        if self.max_cycles < self.min_cycles {
            return bad("max_cycles", "must be at least min_cycles");
        }
        if self.stages == 0 {
            return bad("stages", "must be at least 1");
        }
        Ok(())
    }
}

/// The planned number of cycles and what it is expected to achieve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CyclePlan {
    /// N, cycles per stage (the same for every channel, as all are acquired together).
    pub cycles: usize,
    /// Per channel, σ_c: the standard deviation of one cycle mean, volts.
    pub cycle_sd_v: Vec<f64>,
    /// Per channel, the predicted offset uncertainty σ_c/√(K·N) after the calibration, volts.
    pub predicted_offset_u_v: Vec<f64>,
    /// The channel with the largest σ_c, which set N.
    pub limiting_channel: usize,
    /// Whether every channel's predicted uncertainty meets the target after clamping N.
    pub target_reached: bool,
}

/// Plans N from a pilot zero-input stage.
///
/// Per channel the standard deviation of one cycle mean is taken as
/// σ_c = max(s/√M, s(x̄_c)), where s is the sample standard deviation and s(x̄_c) that of the
/// pilot's cycle means: for white noise both estimate the same thing, while correlated noise
/// (drift, 1/f, hum aliased by the cycle) shows up only in the second.
/// The offset combined over K stages of N cycles then has u = σ_c/√(K·N) (GUM 4.2.3 applied
/// to K·N cycle means), so N = ⌈σ_c²/(K·u_target²)⌉ for the worst channel, clamped to
/// [min_cycles, max_cycles]. Both this ceiling and the `target_reached` comparison allow a
/// relative 10⁻⁹ for floating-point rounding.
///
/// Errors if the configuration is invalid or the pilot has fewer than 2 complete cycles or
/// non-finite values.
pub fn plan_cycles(pilot: &StageData, cfg: &CyclePlanConfig) -> Result<CyclePlan> {
    cfg.validate()?;
    pilot.validate("pilot", 2)?;
    let m = pilot.samples_per_cycle as f64;
    let cycle_sd_v: Vec<f64> = (0..pilot.channels())
        .map(|ch| {
            let white = pilot.sample_stats[ch].std_dev() / m.sqrt();
            let observed = pilot.cycle_stats(ch).map_or(0.0, |s| s.std_dev());
            white.max(observed)
        })
        .collect();
    // Largest σ_c; ties go to the lowest channel index.
    let (limiting_channel, &worst_sd_v) =
        cycle_sd_v
            .iter()
            .enumerate()
            .fold(
                (0, &cycle_sd_v[0]),
                |best, cur| {
                    if cur.1 > best.1 { cur } else { best }
                },
            );
    let k = cfg.stages as f64;
    // N = ⌈σ_c²/(K·u²)⌉, computed in f64 and clamped before converting so that a huge ratio
    // cannot overflow. The ratio is shrunk by RELATIVE_SLACK first so that rounding error on
    // an exact integer ratio cannot add a cycle.
    let ratio = worst_sd_v * worst_sd_v / (k * cfg.target_offset_u_v.powi(2));
    let wanted = (ratio * (1.0 - RELATIVE_SLACK)).ceil();
    let cycles = if wanted >= cfg.max_cycles as f64 {
        cfg.max_cycles
    } else {
        (wanted as usize).clamp(cfg.min_cycles, cfg.max_cycles)
    };
    let predicted_offset_u_v: Vec<f64> = cycle_sd_v
        .iter()
        .map(|sd| sd / (k * cycles as f64).sqrt())
        .collect();
    let target_reached = predicted_offset_u_v
        .iter()
        .all(|&u| u <= cfg.target_offset_u_v * (1.0 + RELATIVE_SLACK));
    Ok(CyclePlan {
        cycles,
        cycle_sd_v,
        predicted_offset_u_v,
        limiting_channel,
        target_reached,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::RunningStats;

    fn cfg(target_offset_u_v: f64) -> CyclePlanConfig {
        CyclePlanConfig {
            target_offset_u_v,
            min_cycles: 2,
            max_cycles: 1000,
            stages: 4,
        }
    }

    /// A pilot with M = 100 whose cycle means are `means[ch]` and whose samples have
    /// standard deviation `sample_sd_v[ch]`.
    fn pilot(means: Vec<Vec<f64>>, sample_sd_v: &[f64]) -> StageData {
        let sample_stats = means
            .iter()
            .zip(sample_sd_v)
            .map(|(m, sd)| {
                let n = (m.len() * 100) as u64;
                RunningStats::from_parts(n, 0.0, sd * sd * (n - 1) as f64)
            })
            .collect();
        StageData {
            samples_per_cycle: 100,
            cycle_means_v: means,
            sample_stats,
        }
    }

    #[test]
    fn white_noise_sets_n_from_sample_sd() {
        // Channel 1: sample sd 100 µV → σ_c = 10 µV; the cycle means scatter less (s = 1 µV).
        let p = pilot(vec![vec![0.0, 1e-6], vec![0.0, 1e-6]], &[10e-6, 100e-6]);
        let plan = plan_cycles(&p, &cfg(1e-6)).unwrap();
        assert_eq!(plan.limiting_channel, 1);
        assert!((plan.cycle_sd_v[1] - 10e-6).abs() < 1e-15);
        // Channel 0: white term 10 µV/√100 = 1 µV beats s(0, 1 µV) = 0.71 µV.
        assert!((plan.cycle_sd_v[0] - 1e-6).abs() < 1e-15);
        // N = ⌈(10 µV)²/(4·(1 µV)²)⌉ = 25.
        assert_eq!(plan.cycles, 25);
        assert!((plan.predicted_offset_u_v[1] - 1e-6).abs() < 1e-15);
        assert!(plan.target_reached);
    }

    #[test]
    fn non_white_noise_raises_sigma() {
        // Sample sd 10 µV → white term 1 µV, but the cycle means scatter by s = 4 µV.
        let p = pilot(vec![vec![-4e-6, 4e-6, -4e-6, 4e-6, 0.0]], &[10e-6]);
        let plan = plan_cycles(&p, &cfg(1e-6)).unwrap();
        assert!((plan.cycle_sd_v[0] - 4e-6).abs() < 1e-15);
        assert_eq!(plan.cycles, 4, "⌈16/4⌉ = 4");
    }

    #[test]
    fn clamping_and_target_flag() {
        let p = pilot(vec![vec![0.0, 0.0]], &[1000e-6]);
        let plan = plan_cycles(
            &p,
            &CyclePlanConfig {
                max_cycles: 50,
                ..cfg(1e-6)
            },
        )
        .unwrap();
        assert_eq!(plan.cycles, 50);
        assert!(!plan.target_reached);
        let quiet = pilot(vec![vec![0.0, 0.0]], &[0.0]);
        let plan = plan_cycles(
            &quiet,
            &CyclePlanConfig {
                min_cycles: 7,
                ..cfg(1e-6)
            },
        )
        .unwrap();
        assert_eq!(plan.cycles, 7);
        assert!(plan.target_reached);
    }

    #[test]
    fn rejects_invalid_config_and_pilot() {
        let p = pilot(vec![vec![0.0, 0.0]], &[1e-6]);
        for bad in [
            CyclePlanConfig {
                min_cycles: 1,
                ..cfg(1e-6)
            },
            CyclePlanConfig {
                max_cycles: 1,
                ..cfg(1e-6)
            },
            CyclePlanConfig {
                stages: 0,
                ..cfg(1e-6)
            },
            cfg(0.0),
            cfg(f64::NAN),
        ] {
            assert!(
                matches!(
                    plan_cycles(&p, &bad),
                    Err(ProcedureError::InvalidArgument { .. })
                ),
                "{bad:?}"
            );
        }
        let short = pilot(vec![vec![0.0]], &[1e-6]);
        assert!(matches!(
            plan_cycles(&short, &cfg(1e-6)),
            Err(ProcedureError::TooFewCycles { cycles: 1, .. })
        ));
    }
}
