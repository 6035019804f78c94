//! Combining one quantity's stage values: plain mean, within-stage uncertainty and the Birge
//! ratio consistency check.
//!
//! The stages are repeated, nominally identical measurements, so their values are averaged
//! with equal weights. If they scatter more than their own (Type A) uncertainties allow —
//! drift of the offset between stages, ripple of the reference — the within-stage uncertainty
//! understates the error, and it is scaled by the Birge ratio.

use serde::{Deserialize, Serialize};

use crate::error::{ProcedureError, Result};
use crate::stats::chi_squared_quantile;

/// Probability level of the χ² consistency test.
pub const CONSISTENCY_LEVEL: f64 = 0.95;

/// The combination of K' stage values of one quantity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Combination {
    /// x̄ = (1/K')·Σ x_s, volts.
    pub mean_v: f64,
    /// The standard uncertainty reported for x̄: `u_within_v`, or Birge-scaled, volts.
    pub u_v: f64,
    /// u_w = √(Σ u_s²)/K', the uncertainty of x̄ from within-stage noise alone (GUM 5.1.2 with
    /// sensitivity 1/K' per stage), volts.
    pub u_within_v: f64,
    /// χ² = Σ (x_s − x̄)²/u_s² (0 for a single stage).
    pub chi_squared: f64,
    /// Birge ratio R = √(χ²/(K' − 1)); 1 for a single stage.
    pub birge_ratio: f64,
    /// Whether χ² exceeded χ²₀.₉₅(K' − 1) so that `u_v` = u_w·R.
    pub birge_applied: bool,
    /// K', the number of stages combined.
    pub stages: usize,
}

/// Combines stage values `values_v` with standard uncertainties `u_v` (same length, ≥ 1).
///
/// x̄ is the plain mean; u_w² = Σ u_s²/K'². With K' ≥ 2 and χ² > χ²₀.₉₅(K' − 1) the stages
/// disagree beyond their noise and u = u_w·√(χ²/(K' − 1)) (Birge ratio scaling); otherwise
/// u = u_w. When all u_s are equal the scaled value is s(x_s)/√K', the Type A uncertainty
/// of the mean of the stage values (GUM 4.2.3), which is what it falls back to if a stage
/// reports u_s = 0 while the values differ (χ² = ∞, reported as `birge_ratio` = ∞):
/// u = max(u_w, s(x_s)/√K').
///
/// Errors on empty or mismatched input, non-finite values, or negative uncertainties.
pub fn combine_values(values_v: &[f64], u_v: &[f64]) -> Result<Combination> {
    if values_v.is_empty() {
        return Err(ProcedureError::Empty {
            what: "stage values",
        });
    }
    if values_v.len() != u_v.len() {
        return Err(ProcedureError::InvalidArgument {
            field: "u_v",
            reason: "needs one uncertainty per stage value",
        });
    }
    if values_v.iter().chain(u_v).any(|x| !x.is_finite()) || u_v.iter().any(|&u| u < 0.0) {
        return Err(ProcedureError::InvalidArgument {
            field: "stage values",
            reason: "values and uncertainties must be finite, uncertainties non-negative",
        });
    }
    let k = values_v.len() as f64;
    let mean_v = values_v.iter().sum::<f64>() / k;
    let u_within_v = u_v.iter().map(|u| u * u).sum::<f64>().sqrt() / k;
    let base = Combination {
        mean_v,
        u_v: u_within_v,
        u_within_v,
        chi_squared: 0.0,
        birge_ratio: 1.0,
        birge_applied: false,
        stages: values_v.len(),
    };
    if values_v.len() < 2 {
        return Ok(base);
    }
    let chi_squared: f64 = values_v
        .iter()
        .zip(u_v)
        .map(|(&x, &u)| {
            let d = x - mean_v;
            match (d == 0.0, u == 0.0) {
                (true, _) => 0.0,
                (false, true) => f64::INFINITY,
                (false, false) => (d / u).powi(2),
            }
        })
        .sum();
    let dof = k - 1.0;
    let birge_ratio = (chi_squared / dof).sqrt();
    if chi_squared <= chi_squared_quantile(CONSISTENCY_LEVEL, dof) {
        return Ok(Combination {
            chi_squared,
            birge_ratio,
            ..base
        });
    }
    let u_v = if chi_squared.is_finite() {
        u_within_v * birge_ratio
    } else {
        let ss: f64 = values_v.iter().map(|x| (x - mean_v).powi(2)).sum();
        u_within_v.max((ss / dof / k).sqrt())
    };
    Ok(Combination {
        u_v,
        chi_squared,
        birge_ratio,
        birge_applied: true,
        ..base
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consistent_stages_keep_within_uncertainty() {
        let c = combine_values(&[1.0, 2.0, 3.0], &[1.0, 1.0, 2.0]).unwrap();
        assert_eq!(c.mean_v, 2.0);
        assert!((c.u_within_v - 6f64.sqrt() / 3.0).abs() < 1e-15);
        assert_eq!(c.u_v, c.u_within_v);
        // χ² = 1 + 0 + 0.25; R = √(1.25/2).
        assert!((c.chi_squared - 1.25).abs() < 1e-15);
        assert!((c.birge_ratio - (0.625f64).sqrt()).abs() < 1e-15);
        assert!(!c.birge_applied);
        assert_eq!(c.stages, 3);
    }

    #[test]
    fn inconsistent_stages_are_birge_scaled() {
        // Values ±10 around 0 with u = 1: χ² = 200 > χ²₀.₉₅(1) = 3.84.
        let c = combine_values(&[-10.0, 10.0], &[1.0, 1.0]).unwrap();
        assert!(c.birge_applied);
        assert!((c.chi_squared - 200.0).abs() < 1e-12);
        assert!((c.birge_ratio - 200f64.sqrt()).abs() < 1e-12);
        // Equal u_s: u = s/√K' = 14.142/√2 = 10.
        assert!((c.u_v - 10.0).abs() < 1e-12);
        assert!((c.u_within_v - 2f64.sqrt() / 2.0).abs() < 1e-15);
    }

    #[test]
    fn single_stage_and_zero_uncertainty() {
        let one = combine_values(&[5.0], &[0.5]).unwrap();
        assert_eq!((one.mean_v, one.u_v, one.birge_ratio), (5.0, 0.5, 1.0));
        assert!(!one.birge_applied);
        let exact = combine_values(&[2.0, 2.0], &[0.0, 0.0]).unwrap();
        assert_eq!((exact.u_v, exact.chi_squared), (0.0, 0.0));
        assert!(!exact.birge_applied);
        let stuck = combine_values(&[1.0, 3.0], &[0.0, 0.0]).unwrap();
        assert!(stuck.birge_applied);
        assert_eq!(stuck.birge_ratio, f64::INFINITY);
        assert!((stuck.u_v - 1.0).abs() < 1e-15, "s/√2 = 1.414/1.414");
    }

    #[test]
    fn rejects_bad_input() {
        assert!(combine_values(&[], &[]).is_err());
        assert!(combine_values(&[1.0], &[]).is_err());
        assert!(combine_values(&[f64::NAN], &[1.0]).is_err());
        assert!(combine_values(&[1.0], &[-1.0]).is_err());
    }
}
