//! Robust rejection of outlying stages (median/MAD rule) before the stages are combined.
//!
//! A glitch during one stage (a relay bouncing, a step in the reference, a burst of
//! interference) biases that stage alone. Scores against the median with a MAD-based scale are
//! not pulled by the outlier itself, unlike a mean/standard-deviation rule, which with K = 5
//! stages can never flag anything beyond (K − 1)/√K = 1.8 σ.

use serde::{Deserialize, Serialize};

use crate::error::{ProcedureError, Result};
use crate::stats::median;

/// 1/Φ⁻¹(3/4): makes the MAD a consistent estimator of σ for normal data.
pub const MAD_TO_SIGMA: f64 = 1.4826;

/// When a stage value counts as outlying.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutlierRule {
    /// Reject if |x − median|/scale exceeds this (finite, > 0; default 4).
    pub threshold: f64,
}

impl Default for OutlierRule {
    fn default() -> Self {
        Self { threshold: 4.0 }
    }
}

impl OutlierRule {
    /// Checks that the threshold is finite and positive.
    pub fn validate(&self) -> Result<()> {
        if self.threshold.is_finite() && self.threshold > 0.0 {
            Ok(())
        } else {
            Err(ProcedureError::InvalidArgument {
                field: "threshold",
                reason: "must be finite and positive",
            })
        }
    }
}

/// One stage value rejected for one channel.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rejection {
    /// The channel.
    pub channel: usize,
    /// The stage index (0-based, in acquisition order).
    pub stage: usize,
    /// Which quantity was outlying: "offset" or "reference_mean".
    pub quantity: &'static str,
    /// The stage's value, volts.
    pub value_v: f64,
    /// The median over the stages, volts.
    pub median_v: f64,
    /// The scale max(1.4826·MAD, median of the stage uncertainties), volts.
    pub scale_v: f64,
    /// |value − median|/scale.
    pub score: f64,
}

/// Robust scores of one quantity's stage values.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Scores {
    pub median_v: f64,
    pub scale_v: f64,
    pub scores: Vec<f64>,
}

/// Scores |x_s − m|/scale with m = median(x), scale = max(1.4826·MAD, median(u)).
///
/// The uncertainty floor keeps the rule from firing on ordinary noise when the MAD of a few
/// stages happens to be tiny. With a zero scale, a deviation scores ∞ and no deviation 0.
/// Inputs must be finite and non-empty (checked by the caller).
pub(crate) fn robust_scores(values_v: &[f64], u_v: &[f64]) -> Scores {
    let mut work = values_v.to_vec();
    let median_v = median(&mut work).unwrap_or(f64::NAN);
    work.iter_mut()
        .zip(values_v)
        .for_each(|(w, x)| *w = (x - median_v).abs());
    let mad_v = median(&mut work).unwrap_or(f64::NAN);
    work.copy_from_slice(u_v);
    let median_u_v = median(&mut work).unwrap_or(f64::NAN);
    let scale_v = (MAD_TO_SIGMA * mad_v).max(median_u_v);
    let scores = values_v
        .iter()
        .map(|x| {
            let d = (x - median_v).abs();
            if d == 0.0 { 0.0 } else { d / scale_v }
        })
        .collect();
    Scores {
        median_v,
        scale_v,
        scores,
    }
}

/// The stages to reject for one channel, given the scores of its quantities.
///
/// A stage is a candidate if any of its scores exceeds the threshold; with fewer than 3 stages
/// nothing is rejected, and at most ⌊(K − 1)/2⌋ stages are (so at least 2, and a majority,
/// remain): the candidates with the largest scores go first. Returns the rejected stage
/// indices in ascending order.
pub(crate) fn stages_to_reject(quantities: &[&Scores], threshold: f64) -> Vec<usize> {
    let k = quantities.first().map_or(0, |q| q.scores.len());
    if k < 3 {
        return Vec::new();
    }
    let stage_score = |s: usize| {
        quantities
            .iter()
            .map(|q| q.scores[s])
            .fold(0.0f64, f64::max)
    };
    let mut candidates: Vec<(usize, f64)> = (0..k)
        .map(|s| (s, stage_score(s)))
        .filter(|&(_, score)| score > threshold)
        .collect();
    candidates.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    candidates.truncate((k - 1) / 2);
    let mut stages: Vec<usize> = candidates.into_iter().map(|(s, _)| s).collect();
    stages.sort_unstable();
    stages
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_use_median_and_mad() {
        // median 2, |d| = 1,0,1,0,98 → MAD 1 → scale 1.4826 (u floor 0.1 is smaller).
        let s = robust_scores(&[1.0, 2.0, 3.0, 2.0, 100.0], &[0.1; 5]);
        assert_eq!(s.median_v, 2.0);
        assert!((s.scale_v - 1.4826).abs() < 1e-12);
        assert!((s.scores[4] - 98.0 / 1.4826).abs() < 1e-9);
        assert_eq!(s.scores[1], 0.0);
        assert_eq!(stages_to_reject(&[&s], 4.0), vec![4]);
    }

    #[test]
    fn uncertainty_floor_protects_tiny_mad() {
        // Three identical values make MAD = 0; the floor median(u) = 1 keeps 3.0 at score 3.
        let s = robust_scores(&[0.0, 0.0, 0.0, 3.0, 5.0], &[1.0; 5]);
        assert_eq!(s.scale_v, 1.0);
        assert_eq!(s.scores[3], 3.0);
        assert_eq!(stages_to_reject(&[&s], 4.0), vec![4]);
        let zero = robust_scores(&[1.0, 1.0, 1.0, 2.0], &[0.0; 4]);
        assert_eq!(zero.scores, vec![0.0, 0.0, 0.0, f64::INFINITY]);
    }

    #[test]
    fn at_most_a_minority_is_rejected_largest_first() {
        // Two outliers among 5: both may go (⌊4/2⌋ = 2); among 4, only the larger (⌊3/2⌋ = 1).
        let five = robust_scores(&[0.0, 0.1, -0.1, 50.0, 60.0], &[0.1; 5]);
        assert_eq!(five.median_v, 0.1);
        assert_eq!(stages_to_reject(&[&five], 4.0), vec![3, 4]);
        // The MAD rule itself rarely flags a majority; the cap is a safety net, so test it on
        // scores directly: 3 candidates among 4 stages, only the largest (7) goes.
        let four = Scores {
            median_v: 0.0,
            scale_v: 1.0,
            scores: vec![5.0, 6.0, 0.0, 7.0],
        };
        assert_eq!(stages_to_reject(&[&four], 4.0), vec![3]);
        let three = robust_scores(&[0.0, 0.1, 60.0], &[0.01; 3]);
        assert_eq!(stages_to_reject(&[&three], 4.0), vec![2]);
        let two = robust_scores(&[0.0, 60.0], &[0.01; 2]);
        assert!(stages_to_reject(&[&two], 4.0).is_empty());
    }

    #[test]
    fn either_quantity_flags_the_stage() {
        let offset = robust_scores(&[0.0, 0.0, 0.0], &[1.0; 3]);
        let reference = robust_scores(&[10.0, 10.0, 20.0], &[1.0; 3]);
        assert_eq!(stages_to_reject(&[&offset, &reference], 4.0), vec![2]);
    }

    #[test]
    fn rule_validation() {
        assert_eq!(OutlierRule::default().threshold, 4.0);
        assert!(OutlierRule { threshold: 0.0 }.validate().is_err());
        assert!(
            OutlierRule {
                threshold: f64::NAN
            }
            .validate()
            .is_err()
        );
        assert!(OutlierRule::default().validate().is_ok());
    }
}
