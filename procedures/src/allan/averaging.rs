//! Averaging chosen from the Allan deviation: cycle length M and cycle count N that stay
//! honest when the noise is not white.
//!
//! The white-noise plan ([`crate::plan_cycles`]) predicts u = σ_c/√(K·N) for the offset
//! averaged over K stages of N cycles. With drift (random walk, flicker, ramp) the cycle
//! means are correlated and that prediction is too small. From the fitted model
//! σ²(τ) = Σ C_k τ^k ([`NoiseTerms`]):
//!
//! 1. the cycle time τ_c = M/rate is cut to the Allan minimum τ_min if it exceeds it
//!    (averaging longer than τ_min does not help, IEEE 952 C.3; use more cycles instead);
//! 2. each cycle mean scatters by σ_c = σ_A(τ_c) (the Allan variance is half the mean
//!    square difference of adjacent τ_c-averages, so it is free of slow drift);
//! 3. the offset over the whole calibration is predicted as
//!    u² = σ_c²/(K·N) + C₀ + C₁·T + C₂·T², with T = 2·K·N·τ_c the span of the alternating
//!    zero and full-scale stages: the non-white part of the model at the span is what
//!    averaging cannot remove (for a random walk, C₁·T = K²T/3 is the variance of its mean
//!    over T about its starting value);
//! 4. the noise is itself an estimate: σ_c is also taken at the upper end of the curve's
//!    confidence interval at τ_c (the ratio ci_high/σ̂ of the curve, interpolated in log τ,
//!    applied to the model), giving u_upper;
//! 5. N is the smallest count in [min_cycles, max_cycles] with u_upper ≤ target, or, if
//!    none reaches it, the count with the smallest u (flagged as not reached).
//!
//! For white noise C₀ = C₁ = C₂ = 0 and σ_c = σ/√M, so the plan is the white-noise one with
//! σ_c at its upper bound. The intervals are Greenhall's for the identified noise type
//! (`edf.rs`); they are tighter than a bound valid for every type, and N falls with them.

use serde::{Deserialize, Serialize};

use super::{AllanPoint, ChannelNoise, NoiseTerms};
use crate::error::{ProcedureError, Result};
use crate::plan::CyclePlanConfig;

/// An averaging plan derived from an Allan analysis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AllanPlan {
    /// M, samples per cycle (the requested M, or fewer if it exceeded the Allan minimum).
    pub samples_per_cycle: usize,
    /// N, cycles per stage.
    pub cycles: usize,
    /// σ_A at the cycle time, the scatter of one cycle mean, in the unit of the samples.
    pub cycle_adev: f64,
    /// Predicted standard uncertainty of the averaged offset (step 3 of the module doc).
    pub predicted_u: f64,
    /// The same with σ_c at the upper end of the curve's interval (step 4); N is chosen on it.
    pub predicted_u_upper: f64,
    /// That upper end over σ̂ at τ_c (1 without a curve).
    pub upper_ratio: f64,
    /// τ of the model's Allan minimum, s (infinite if the model has no minimum: white).
    pub minimum_tau_s: f64,
    /// Whether M was cut to the Allan minimum.
    pub cycle_shortened: bool,
    /// Whether `predicted_u` meets the target.
    pub target_reached: bool,
}

/// Plans M and N from the analysis `noise` of a recording at `rate_hz` (its fitted terms
/// and its Allan curve's intervals), starting from the requested `samples_per_cycle` and the
/// target and bounds of `cfg`. Errors if the analysis has no terms.
pub fn plan_from_allan(
    noise: &ChannelNoise,
    rate_hz: f64,
    samples_per_cycle: usize,
    cfg: &CyclePlanConfig,
) -> Result<AllanPlan> {
    let terms = noise
        .terms
        .as_ref()
        .ok_or(ProcedureError::InvalidArgument {
            field: "noise",
            reason: "the recording is too short for an Allan fit",
        })?;
    plan_from_terms(terms, &noise.allan.points, rate_hz, samples_per_cycle, cfg)
}

/// [`plan_from_allan`] from the `terms` and the Allan curve `points` (may be empty: no
/// interval, upper ratio 1).
pub fn plan_from_terms(
    terms: &NoiseTerms,
    points: &[AllanPoint],
    rate_hz: f64,
    samples_per_cycle: usize,
    cfg: &CyclePlanConfig,
) -> Result<AllanPlan> {
    cfg.validate()?;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(ProcedureError::InvalidArgument {
            field: "rate_hz",
            reason: "must be finite and positive",
        });
    }
    if samples_per_cycle == 0 {
        return Err(ProcedureError::InvalidArgument {
            field: "samples_per_cycle",
            reason: "must be at least 1",
        });
    }
    let c = terms.model_coefficients;
    let tau0_s = 1.0 / rate_hz;
    let minimum_tau_s = model_minimum_tau_s(terms, tau0_s);
    let requested_tau_s = samples_per_cycle as f64 * tau0_s;
    let cycle_shortened = requested_tau_s > minimum_tau_s;
    let m = if cycle_shortened {
        ((minimum_tau_s * rate_hz).floor() as usize).clamp(1, samples_per_cycle)
    } else {
        samples_per_cycle
    };
    let tau_c_s = m as f64 * tau0_s;
    let cycle_adev = terms.model_adev(tau_c_s);
    let upper_ratio = upper_ratio_at(points, tau_c_s);
    let k = cfg.stages as f64;
    let predicted = |n: usize, sigma_c: f64| {
        let span_s = 2.0 * k * n as f64 * tau_c_s;
        let drift = c[2] + c[3] * span_s + c[4] * span_s * span_s;
        (sigma_c * sigma_c / (k * n as f64) + drift).sqrt()
    };
    let upper = |n: usize| predicted(n, cycle_adev * upper_ratio);
    let chosen = (cfg.min_cycles..=cfg.max_cycles)
        .find(|&n| upper(n) <= cfg.target_offset_u_v)
        .unwrap_or_else(|| {
            (cfg.min_cycles..=cfg.max_cycles)
                .min_by(|&a, &b| upper(a).total_cmp(&upper(b)))
                .unwrap_or(cfg.min_cycles)
        });
    let predicted_u_upper = upper(chosen);
    Ok(AllanPlan {
        samples_per_cycle: m,
        cycles: chosen,
        cycle_adev,
        predicted_u: predicted(chosen, cycle_adev),
        predicted_u_upper,
        upper_ratio,
        minimum_tau_s,
        cycle_shortened,
        target_reached: predicted_u_upper <= cfg.target_offset_u_v,
    })
}

/// ci_high/σ̂ of the curve at `tau_s`, interpolated in log τ between the points around it
/// (the nearest end point outside the curve); 1 if no point has a finite interval.
fn upper_ratio_at(points: &[AllanPoint], tau_s: f64) -> f64 {
    let usable: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.dev > 0.0 && p.ci_high.is_finite() && p.tau_s > 0.0)
        .map(|p| (p.tau_s.ln(), (p.ci_high / p.dev).ln()))
        .collect();
    let x = tau_s.ln();
    let ln_ratio = match usable.iter().position(|p| p.0 >= x) {
        None => usable.last().map(|p| p.1),
        Some(0) => usable.first().map(|p| p.1),
        Some(i) => {
            let (a, b) = (usable[i - 1], usable[i]);
            Some(a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0))
        }
    };
    ln_ratio.map_or(1.0, f64::exp)
}

/// τ of the minimum of the model σ_A(τ), scanned on 40 points per decade from τ₀ to 10⁹·τ₀;
/// infinite if the model still falls at the end (white noise only).
fn model_minimum_tau_s(terms: &NoiseTerms, tau0_s: f64) -> f64 {
    let steps = 9 * 40;
    let (mut best_tau, mut best) = (tau0_s, f64::INFINITY);
    for i in 0..=steps {
        let tau = tau0_s * 10f64.powf(i as f64 / 40.0);
        let v = terms.model_adev(tau);
        if v < best {
            best = v;
            best_tau = tau;
        }
    }
    if best_tau >= tau0_s * 10f64.powf(8.9) {
        f64::INFINITY
    } else {
        best_tau
    }
}
