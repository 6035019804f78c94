//! Channel calibration: offset and gain per channel from K zero/full-scale stage pairs.
//!
//! Model (method notes §3): v_nominal = gain·v_in + offset_v + noise. A zero stage (inputs
//! shorted) measures ō; a full-scale stage (inputs at the reference U_ref) measures
//! r̄ = gain·U_ref + ō. Each stage pair gives a [`StageEstimate`]; [`combine_stages`] rejects
//! outlying stages, averages the rest and propagates the uncertainties (GUM 5.1.2) into a
//! [`ChannelEstimate`]. A corrected reading is (v_nominal − offset_v)/gain ([`apply`]).

use serde::{Deserialize, Serialize};

use crate::combine::{Combination, combine_values};
use crate::cycles::StageData;
use crate::error::{ProcedureError, Result};
use crate::robust::{OutlierRule, Rejection, robust_scores, stages_to_reject};
use crate::stats::chi_squared_quantile;

/// The reference voltage source: certificate value and its standard uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// U_ref, the certified value, volts (finite, non-zero).
    pub value_v: f64,
    /// u(U_ref), its standard uncertainty (certificate's expanded uncertainty / k), volts.
    pub u_v: f64,
}

impl Reference {
    /// Checks that the value is finite and non-zero and the uncertainty finite, ≥ 0.
    pub fn validate(&self) -> Result<()> {
        if !(self.value_v.is_finite() && self.value_v != 0.0) {
            return Err(ProcedureError::InvalidReference {
                reason: "value_v must be finite and non-zero",
            });
        }
        if !(self.u_v.is_finite() && self.u_v >= 0.0) {
            return Err(ProcedureError::InvalidReference {
                reason: "u_v must be finite and non-negative",
            });
        }
        Ok(())
    }
}

/// One stage pair's result for one channel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageEstimate {
    /// ō_s, mean of the zero stage's cycle means, volts.
    pub offset_v: f64,
    /// u(ō_s), Type A (GUM 4.2.3), volts.
    pub offset_u_v: f64,
    /// r̄_s, mean of the full-scale stage's cycle means, volts.
    pub reference_mean_v: f64,
    /// u(r̄_s), Type A (GUM 4.2.3), volts.
    pub reference_mean_u_v: f64,
    /// gain_s = (r̄_s − ō_s)/U_ref.
    pub gain: f64,
}

/// Per-channel estimates from one zero stage and one full-scale stage.
///
/// Both stages need ≥ 2 complete cycles (for a Type A uncertainty) and the same channels.
pub fn stage_estimate(
    zero: &StageData,
    reference_stage: &StageData,
    reference: Reference,
) -> Result<Vec<StageEstimate>> {
    reference.validate()?;
    zero.validate("zero stage", 2)?;
    reference_stage.validate("reference stage", 2)?;
    if reference_stage.channels() != zero.channels() {
        return Err(ProcedureError::ChannelCountMismatch {
            what: "reference stage",
            expected: zero.channels(),
            got: reference_stage.channels(),
        });
    }
    // After validation every channel has ≥ 2 finite cycle means, so these are Some.
    let get =
        |d: &StageData, ch, f: fn(&StageData, usize) -> Option<f64>| f(d, ch).unwrap_or(f64::NAN);
    Ok((0..zero.channels())
        .map(|ch| {
            let offset_v = get(zero, ch, StageData::mean_v);
            let reference_mean_v = get(reference_stage, ch, StageData::mean_v);
            StageEstimate {
                offset_v,
                offset_u_v: get(zero, ch, StageData::mean_u_v),
                reference_mean_v,
                reference_mean_u_v: get(reference_stage, ch, StageData::mean_u_v),
                gain: (reference_mean_v - offset_v) / reference.value_v,
            }
        })
        .collect())
}

/// A channel's calibration coefficients and their uncertainties.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChannelEstimate {
    /// ō, the offset coefficient, volts.
    pub offset_v: f64,
    /// u(ō), volts.
    pub offset_u_v: f64,
    /// g = (r̄ − ō)/U_ref, the gain coefficient (dimensionless, ≈ 1).
    pub gain: f64,
    /// u(g), including the reference's share.
    pub gain_u: f64,
    /// r̄, the combined full-scale reading, volts.
    pub reference_mean_v: f64,
    /// u(r̄), volts.
    pub reference_mean_u_v: f64,
    /// K', the stages kept after outlier rejection.
    pub stages_used: usize,
    /// Birge ratio of the offset's stage values (see [`combine_values`]).
    pub offset_birge_ratio: f64,
    /// Whether u(ō) was scaled by the Birge ratio.
    pub offset_birge_applied: bool,
    /// |g|·u(U_ref)/|U_ref|, the reference's (Type B) share of `gain_u`, common to all channels.
    pub gain_u_reference: f64,
}

impl ChannelEstimate {
    /// cov(ō, g) = −u²(ō)/U_ref.
    ///
    /// g = (r̄ − ō)/U_ref depends on ō with sensitivity ∂g/∂ō = −1/U_ref, while r̄ and U_ref
    /// are independent of ō, so cov(ō, g) = (∂g/∂ō)·u²(ō) (GUM 5.2.2 applied to the pair).
    /// Use it when propagating the uncertainty of a corrected reading
    /// (v − ō)/g, whose two coefficients are therefore correlated.
    pub fn offset_gain_covariance(&self, reference: Reference) -> f64 {
        -self.offset_u_v * self.offset_u_v / reference.value_v
    }

    /// The corrected reading (v_nominal − ō)/g, volts (see [`apply`]).
    pub fn correct(&self, v_nominal: f64) -> f64 {
        apply(self.offset_v, self.gain, v_nominal)
    }
}

/// How one channel's stages were combined (audit detail behind a [`ChannelEstimate`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChannelCombination {
    /// Indices of the stages kept, ascending.
    pub kept_stages: Vec<usize>,
    /// The offset combination.
    pub offset: Combination,
    /// The full-scale reading combination (its Birge ratio flags reference ripple or drift).
    pub reference_mean: Combination,
}

/// The result of [`combine_stages`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CombinedEstimates {
    /// Per channel estimates.
    pub channels: Vec<ChannelEstimate>,
    /// Every rejected (channel, stage, quantity), by channel then stage.
    pub rejections: Vec<Rejection>,
    /// Per channel combination details, same order as `channels`.
    pub details: Vec<ChannelCombination>,
}

/// Rejects outlying stages and combines the rest, per channel.
///
/// `stages` is `[stage][channel]`. Per channel, with K ≥ 3 stages, the stage offsets and the
/// stage reference means are each scored robustly (see [`OutlierRule`]); a stage outlying in
/// either is dropped for that channel (both quantities, so g uses matching pairs), but never
/// more than ⌊(K − 1)/2⌋ stages. The kept stages are combined with [`combine_values`] and
///
/// * g = (r̄ − ō)/U_ref,
/// * u²(g) = (u²(r̄) + u²(ō))/U_ref² + g²·u²(U_ref)/U_ref² (GUM 5.1.2; ō and r̄ come from
///   separate stages, so they are uncorrelated; the last term is the certificate's Type B
///   contribution, reported alone as `gain_u_reference`).
pub fn combine_stages(
    stages: &[Vec<StageEstimate>],
    reference: Reference,
    rule: OutlierRule,
) -> Result<CombinedEstimates> {
    reference.validate()?;
    rule.validate()?;
    let channels = validate_stages(stages)?;
    let u_ref_v = reference.value_v;
    let mut out = CombinedEstimates {
        channels: Vec::with_capacity(channels),
        rejections: Vec::new(),
        details: Vec::with_capacity(channels),
    };
    for ch in 0..channels {
        let column = |f: fn(&StageEstimate) -> f64| -> Vec<f64> {
            stages.iter().map(|s| f(&s[ch])).collect()
        };
        let (off, off_u) = (column(|e| e.offset_v), column(|e| e.offset_u_v));
        let (refm, refm_u) = (
            column(|e| e.reference_mean_v),
            column(|e| e.reference_mean_u_v),
        );
        let off_scores = robust_scores(&off, &off_u);
        let ref_scores = robust_scores(&refm, &refm_u);
        let mut rejected = stages_to_reject(&[&off_scores, &ref_scores], rule.threshold);
        let kept = |rejected: &[usize]| -> Vec<usize> {
            (0..stages.len())
                .filter(|s| !rejected.contains(s))
                .collect()
        };
        let pick = |kept: &[usize], v: &[f64]| -> Vec<f64> { kept.iter().map(|&s| v[s]).collect() };
        let combine = |kept: &[usize]| -> Result<(Combination, Combination)> {
            Ok((
                combine_values(&pick(kept, &off), &pick(kept, &off_u))?,
                combine_values(&pick(kept, &refm), &pick(kept, &refm_u))?,
            ))
        };
        let mut kept_stages = kept(&rejected);
        let (mut offset, mut reference_mean) = combine(&kept_stages)?;
        // An outlier is an isolated stage: the stages that remain must agree within their
        // noise. If they clearly do not (drift: the stages wander, and the median rule would
        // only cut off the ends of the walk), nothing is rejected and the Birge ratio over all
        // stages carries the disagreement into the uncertainty. "Clearly": the spread of the
        // kept stages against their pooled within-stage variance, χ² = Σ(x_s − x̄)²/mean(u_s²),
        // exceeds its 99.99 % quantile. The u_s are estimates themselves (N − 1 degrees of freedom
        // each), so the statistic has a heavier tail than χ²; drift gives values in the hundreds.
        let disagree = |values: &[f64], u: &[f64]| {
            let n = values.len();
            if n < 2 {
                return false;
            }
            let mean = values.iter().sum::<f64>() / n as f64;
            let pooled = u.iter().map(|u| u * u).sum::<f64>() / n as f64;
            let chi2 = values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / pooled;
            pooled > 0.0 && chi2 > chi_squared_quantile(0.9999, (n - 1) as f64)
        };
        let clearly_disagree = |kept: &[usize]| {
            disagree(&pick(kept, &off), &pick(kept, &off_u))
                || disagree(&pick(kept, &refm), &pick(kept, &refm_u))
        };
        if !rejected.is_empty() && clearly_disagree(&kept_stages) {
            rejected.clear();
            kept_stages = kept(&rejected);
            (offset, reference_mean) = combine(&kept_stages)?;
        }
        for &stage in &rejected {
            let quantities = [
                ("offset", &off_scores, &off),
                ("reference_mean", &ref_scores, &refm),
            ];
            for (quantity, scores, values) in quantities {
                if scores.scores[stage] > rule.threshold {
                    out.rejections.push(Rejection {
                        channel: ch,
                        stage,
                        quantity,
                        value_v: values[stage],
                        median_v: scores.median_v,
                        scale_v: scores.scale_v,
                        score: scores.scores[stage],
                    });
                }
            }
        }
        let gain = (reference_mean.mean_v - offset.mean_v) / u_ref_v;
        let gain_u_reference = (gain * reference.u_v / u_ref_v).abs();
        // GUM 5.1.2: u²(g) = (u²(r̄) + u²(ō))/U_ref² + g²·u²(U_ref)/U_ref².
        let gain_u = ((reference_mean.u_v.powi(2) + offset.u_v.powi(2)) / u_ref_v.powi(2)
            + gain_u_reference.powi(2))
        .sqrt();
        out.channels.push(ChannelEstimate {
            offset_v: offset.mean_v,
            offset_u_v: offset.u_v,
            gain,
            gain_u,
            reference_mean_v: reference_mean.mean_v,
            reference_mean_u_v: reference_mean.u_v,
            stages_used: kept_stages.len(),
            offset_birge_ratio: offset.birge_ratio,
            offset_birge_applied: offset.birge_applied,
            gain_u_reference,
        });
        out.details.push(ChannelCombination {
            kept_stages,
            offset,
            reference_mean,
        });
    }
    Ok(out)
}

/// Checks `[stage][channel]` is non-empty, rectangular and finite; returns the channel count.
fn validate_stages(stages: &[Vec<StageEstimate>]) -> Result<usize> {
    let channels = stages
        .first()
        .ok_or(ProcedureError::Empty { what: "stages" })?
        .len();
    if channels == 0 {
        return Err(ProcedureError::Empty {
            what: "stage channels",
        });
    }
    for (stage, estimates) in stages.iter().enumerate() {
        if estimates.len() != channels {
            return Err(ProcedureError::ChannelCountMismatch {
                what: "stage estimates",
                expected: channels,
                got: estimates.len(),
            });
        }
        for (channel, e) in estimates.iter().enumerate() {
            let values = [
                e.offset_v,
                e.offset_u_v,
                e.reference_mean_v,
                e.reference_mean_u_v,
            ];
            if values.iter().any(|x| !x.is_finite()) {
                return Err(ProcedureError::NonFinite {
                    what: "value in stage",
                    channel,
                    index: Some(stage),
                });
            }
            if e.offset_u_v < 0.0 || e.reference_mean_u_v < 0.0 {
                return Err(ProcedureError::InvalidArgument {
                    field: "stage estimate uncertainty",
                    reason: "must be non-negative",
                });
            }
        }
    }
    Ok(channels)
}

/// Channels whose gain deviates from 1 by more than `expected_gain_tolerance` (e.g. 0.01),
/// as (channel, gain). A gain far from 1 (or non-finite) means the reference is out of
/// tolerance or not connected, not that the channel is bad: check the wiring first.
pub fn check_reference(
    estimates: &[ChannelEstimate],
    expected_gain_tolerance: f64,
) -> Vec<(usize, f64)> {
    estimates
        .iter()
        .enumerate()
        // A NaN gain (or tolerance) is not "within" and is reported too.
        .filter(|(_, e)| {
            let within = (e.gain - 1.0).abs() <= expected_gain_tolerance;
            !within
        })
        .map(|(ch, e)| (ch, e.gain))
        .collect()
}

/// Applies coefficients to a nominal reading: v_in = (v_nominal − offset_v)/gain, volts
/// (the model v_nominal = gain·v_in + offset_v solved for v_in). A zero gain gives ±∞/NaN.
pub fn apply(c_offset_v: f64, c_gain: f64, v_nominal: f64) -> f64 {
    (v_nominal - c_offset_v) / c_gain
}

#[cfg(test)]
#[path = "channel_tests.rs"]
mod tests;
