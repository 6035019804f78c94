//! Noise characterization: overlapping Allan and Hadamard deviations with chi-squared
//! confidence intervals, and the IEEE Std 952-1997 noise terms read from them.
//!
//! The thesis chose its averaging "by experiment"; this module measures the noise instead.
//! A recording of one channel (volts at a fixed rate) becomes [`CumulativeSums`] in one pass,
//! then an [`AllanCurve`] on the octave grid m = 1, 2, 4, … (τ = m/rate, up to the largest m
//! with one full term) with the noise type identified at each τ and Greenhall's intervals
//! for it, then [`NoiseTerms`] (Q, N, B, K, R with units and uncertainties, fitted by
//! generalized least squares with the points' correlations, and a goodness-of-fit test
//! [`FitCheck`] without which no term is called significant). `docs/noise.md` states the
//! method and the measured false-alarm rates.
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
mod covariance;
mod deviation;
mod edf;
mod fit;
mod greenhall;
mod noise_id;
mod streaming;
mod terms;

use serde::{Deserialize, Serialize};

pub use averaging::{AllanPlan, plan_from_allan, plan_from_terms};
pub use deviation::{CumulativeSums, DeviationKind, SumsBuilder};
pub use edf::{
    chi_squared_cdf, chi_squared_quantile_exact, confidence_interval, equivalent_dof, point_edf,
};
pub use fit::{FIT_LEVEL, FitCheck, SIGNIFICANCE_Z, TauRange};
pub use greenhall::edf_greenhall;
pub use noise_id::{MAX_MEANS, MIN_MEANS, NoiseId, assign_types, identify};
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
    /// Equivalent degrees of freedom ν (Greenhall's, for `noise_alpha`).
    pub edf: f64,
    /// The noise type the EDF assumes: α of S_y ∝ f^α identified at this τ (lag-1
    /// autocorrelation, `noise_id`), or carried from a shorter τ; `None` on curves stored
    /// before the identification existed.
    #[serde(default)]
    pub noise_alpha: Option<i32>,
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
    let n = sums.len();
    let variances = sums.octave_grid(kind).into_iter().filter_map(|m| {
        sums.variance(kind, m).map(|(var, n_terms)| {
            let means = sums.block_means(m, id_means(n, m));
            (m, var, n_terms, identify(&means, kind.span() as u32))
        })
    });
    curve_from_variances(kind, sums.rate_hz(), n, confidence, variances)
}

/// How many m-averages the noise identification at m uses on n samples: the first
/// ⌊(n − 1)/m⌋, at most [`MAX_MEANS`] (the same in one pass and in memory).
fn id_means(n: usize, m: usize) -> usize {
    ((n - 1) / m.max(1)).min(MAX_MEANS)
}

/// The curve of `kind` from its variances `(m, σ², n_terms, noise id)` on a recording of
/// `n` samples at `rate_hz`: deviations, the noise type per τ, Greenhall's EDF for it and
/// intervals at `confidence` (shared by the in-memory sums and the streaming
/// [`OctavePass`]).
fn curve_from_variances(
    kind: DeviationKind,
    rate_hz: f64,
    n: usize,
    confidence: f64,
    variances: impl Iterator<Item = (usize, f64, usize, Option<NoiseId>)>,
) -> AllanCurve {
    let rows: Vec<_> = variances.collect();
    let ids: Vec<Option<NoiseId>> = rows.iter().map(|r| r.3).collect();
    let lowest = match kind {
        DeviationKind::Allan => -2,
        DeviationKind::Hadamard => -4,
    };
    let types = assign_types(&ids, lowest);
    let points = rows
        .into_iter()
        .zip(types)
        .map(|((m, var, n_terms, _), alpha)| {
            let dev = var.sqrt();
            let edf = point_edf(kind, alpha, n, m);
            let (ci_low, ci_high) = confidence_interval(dev, edf, confidence);
            AllanPoint {
                m,
                tau_s: m as f64 / rate_hz,
                dev,
                ci_low,
                ci_high,
                n_terms,
                edf,
                noise_alpha: Some(alpha),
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
