//! Noise characterization: overlapping Allan and Hadamard deviations with chi-squared
//! confidence intervals, and the IEEE Std 952-1997 noise terms read from them.
//!
//! The thesis chose its averaging "by experiment"; this module measures the noise instead.
//! A recording of one channel (volts at a fixed rate) becomes [`CumulativeSums`] in one pass,
//! then an [`AllanCurve`] on the octave grid m = 1, 2, 4, … (τ = m/rate, up to the largest m
//! with one full term), then [`NoiseTerms`] (Q, N, B, K, R with units and uncertainties).
//! A recording too long to hold (a 24-hour run) is analysed instead in one forward pass
//! over its stored integer codes with [`OctavePass`], in bounded memory, to the same values.
//! [`plan_from_allan`] turns the terms into an averaging plan that stays honest when the noise
//! is not white.
//!
//! ```
//! use strapcal_procedures::allan::{CumulativeSums, DeviationKind, allan_curve};
//! // A ramp of 1 V/s sampled at 10 Hz: σ_A = R·τ/√2 (IEEE 952 C.1.5), Hadamard 0.
//! let sums = CumulativeSums::from_samples((0..1000).map(|i| i as f64 * 0.1), 10.0, 0).unwrap();
//! let adev = allan_curve(&sums, DeviationKind::Allan, 0.95);
//! assert!((adev.points[3].dev - 0.8 / 2f64.sqrt()).abs() < 1e-9);
//! let hdev = allan_curve(&sums, DeviationKind::Hadamard, 0.95);
//! assert!(hdev.points.iter().all(|p| p.dev < 1e-9));
//! ```

mod averaging;
mod deviation;
mod edf;
mod streaming;
mod terms;

use serde::{Deserialize, Serialize};

pub use averaging::{AllanPlan, plan_from_allan};
pub use deviation::{CumulativeSums, DeviationKind, SumsBuilder};
pub use edf::{chi_squared_cdf, chi_squared_quantile_exact, confidence_interval, equivalent_dof};
pub use streaming::OctavePass;
pub use terms::{FLICKER_FACTOR, NoiseTerm, NoiseTerms, extract_terms};

use crate::error::Result;

/// One point of a deviation curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AllanPoint {
    /// Averaging factor m (τ = m/rate).
    pub m: usize,
    /// Averaging time τ, s.
    pub tau_s: f64,
    /// The deviation σ(τ), in the unit of the samples.
    pub dev: f64,
    /// Lower end of the confidence interval.
    pub ci_low: f64,
    /// Upper end of the confidence interval.
    pub ci_high: f64,
    /// Number of (overlapping) terms in the sum.
    pub n_terms: usize,
    /// Equivalent degrees of freedom ν.
    pub edf: f64,
}

/// A deviation curve on the octave grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AllanCurve {
    /// Which deviation.
    pub kind: DeviationKind,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Confidence level of the intervals, e.g. 0.95.
    pub confidence: f64,
    /// Points in increasing τ.
    pub points: Vec<AllanPoint>,
}

/// The `kind` deviation of `sums` on the octave grid, with intervals at `confidence`.
pub fn allan_curve(sums: &CumulativeSums, kind: DeviationKind, confidence: f64) -> AllanCurve {
    let variances = sums.octave_grid(kind).into_iter().filter_map(|m| {
        sums.variance(kind, m)
            .map(|(var, n_terms)| (m, var, n_terms))
    });
    curve_from_variances(kind, sums.rate_hz(), sums.len(), confidence, variances)
}

/// The curve of `kind` from its variances `(m, σ², n_terms)` on a recording of `n` samples at
/// `rate_hz`: deviations, EDF and intervals at `confidence` (shared by the in-memory sums and
/// the streaming [`OctavePass`]).
fn curve_from_variances(
    kind: DeviationKind,
    rate_hz: f64,
    n: usize,
    confidence: f64,
    variances: impl Iterator<Item = (usize, f64, usize)>,
) -> AllanCurve {
    let points = variances
        .map(|(m, var, n_terms)| {
            let dev = var.sqrt();
            let edf = equivalent_dof(kind, n, m);
            let (ci_low, ci_high) = confidence_interval(dev, edf, confidence);
            AllanPoint {
                m,
                tau_s: m as f64 / rate_hz,
                dev,
                ci_low,
                ci_high,
                n_terms,
                edf,
            }
        })
        .collect();
    AllanCurve {
        kind,
        rate_hz,
        confidence,
        points,
    }
}

/// A channel's report from its two curves: the IEEE 952 terms read off the Allan curve.
fn noise_from_curves(
    samples: usize,
    allan: AllanCurve,
    hadamard: AllanCurve,
    unit: &str,
) -> ChannelNoise {
    let terms = extract_terms(&allan.points, unit);
    ChannelNoise {
        samples,
        allan,
        hadamard,
        terms,
    }
}

/// Everything the noise procedure reports for one channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChannelNoise {
    /// Number of samples analysed.
    pub samples: usize,
    /// Overlapping Allan deviation.
    pub allan: AllanCurve,
    /// Overlapping Hadamard deviation (insensitive to linear drift).
    pub hadamard: AllanCurve,
    /// IEEE 952 terms from the Allan curve (`None` if it has fewer than two points).
    pub terms: Option<NoiseTerms>,
}

/// Analyses one channel's recording: `samples` in `unit` at `rate_hz`, intervals at
/// `confidence`. `channel` only names the channel in errors.
pub fn analyze<I>(
    samples: I,
    rate_hz: f64,
    unit: &str,
    confidence: f64,
    channel: usize,
) -> Result<ChannelNoise>
where
    I: IntoIterator<Item = f64>,
{
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(crate::ProcedureError::InvalidArgument {
            field: "confidence",
            reason: "must be in (0, 1)",
        });
    }
    let sums = CumulativeSums::from_samples(samples, rate_hz, channel)?;
    Ok(analyze_sums(&sums, unit, confidence))
}

/// [`analyze`] on sums already built (e.g. with [`SumsBuilder`]); `confidence` ∈ (0, 1).
pub fn analyze_sums(sums: &CumulativeSums, unit: &str, confidence: f64) -> ChannelNoise {
    let allan = allan_curve(sums, DeviationKind::Allan, confidence);
    let hadamard = allan_curve(sums, DeviationKind::Hadamard, confidence);
    noise_from_curves(sums.len(), allan, hadamard, unit)
}
