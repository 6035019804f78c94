//! Which power-law noise dominates at each τ: the lag-1 autocorrelation method of
//! W. J. Riley and C. A. Greenhall, "Power law noise identification using the lag 1
//! autocorrelation", 18th EFTF (2004).
//!
//! For a rate-like signal (frequency data) at averaging factor m, the n/m non-overlapping
//! m-averages ȳ_k are detrended (least-squares line) and their lag-1 autocorrelation
//!
//! ```text
//!     r₁ = Σ_k (x_k − x̄)(x_{k+1} − x̄) / Σ_k (x_k − x̄)²                          (Riley eq. 2)
//! ```
//!
//! taken; with δ = r₁/(1 + r₁), while δ ≥ 0.25 and fewer than d_max differences were taken,
//! the series is differenced once more (d += 1). The noise exponent of S_y ∝ f^α is then
//! α = −2(δ + d), and the type its nearest integer α = −round(2δ) − 2d. d_max is 2 for the
//! Allan and 3 for the Hadamard variance. At least 30 averages are needed; a τ with fewer
//! takes the type of the next shorter τ (see [`assign_types`]). This follows allantools
//! 2024.6 `autocorr_noise_id(…, data_type="freq")`, checked against it on the same data.
//!
//! A recording analysed in one pass keeps at most [`MAX_MEANS`] averages per τ, its first
//! ones: the statistic needs tens of points, not millions, and the memory stays bounded.

use serde::{Deserialize, Serialize};

/// Averages kept per τ for the identification.
pub const MAX_MEANS: usize = 1 << 16;

/// Fewest averages the identification accepts.
pub const MIN_MEANS: usize = 30;

/// The result of one identification.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseId {
    /// The noise type: exponent α of S_y(f) ∝ f^α, rounded (2 white PM … −2 random-walk FM).
    pub alpha: i32,
    /// The unrounded estimate −2(δ + d).
    pub alpha_estimate: f64,
    /// Differences taken.
    pub differences: u32,
    /// δ = r₁/(1 + r₁) of the last series.
    pub delta: f64,
}

/// Identifies the dominant noise of the averages `means` (of a rate-like signal), differencing
/// at most `max_differences` times; `None` with fewer than [`MIN_MEANS`] averages.
pub fn identify(means: &[f64], max_differences: u32) -> Option<NoiseId> {
    if means.len() < MIN_MEANS {
        return None;
    }
    let mut x = detrend_linear(means);
    let mut d = 0;
    loop {
        let r1 = lag1_acf(&x);
        let delta = r1 / (1.0 + r1);
        if delta < 0.25 || d >= max_differences || x.len() < 3 {
            return Some(NoiseId {
                alpha: (-(2.0 * delta).round_ties_even() - 2.0 * f64::from(d)) as i32,
                alpha_estimate: -2.0 * (delta + f64::from(d)),
                differences: d,
                delta,
            });
        }
        x = x.windows(2).map(|w| w[1] - w[0]).collect();
        d += 1;
    }
}

/// The noise type at every τ of a curve from its identifications (in increasing τ): a τ
/// without one takes the type of the next shorter τ, and white FM (α = 0) if none has one.
/// Types are kept within `lowest` … 2 (−2 for the Allan variance, −4 for the Hadamard).
pub fn assign_types(ids: &[Option<NoiseId>], lowest: i32) -> Vec<i32> {
    let mut last = 0;
    ids.iter()
        .map(|id| {
            if let Some(id) = id {
                last = id.alpha.clamp(lowest, 2);
            }
            last
        })
        .collect()
}

/// `x` less its least-squares line over the index.
fn detrend_linear(x: &[f64]) -> Vec<f64> {
    let n = x.len() as f64;
    let t_mean = (n - 1.0) / 2.0;
    let x_mean = x.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, v) in x.iter().enumerate() {
        let dt = k as f64 - t_mean;
        sxy += dt * (v - x_mean);
        sxx += dt * dt;
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    x.iter()
        .enumerate()
        .map(|(k, v)| v - x_mean - slope * (k as f64 - t_mean))
        .collect()
}

/// Lag-1 autocorrelation (Riley eq. 2); 0 for a constant series.
fn lag1_acf(x: &[f64]) -> f64 {
    let mu = x.iter().sum::<f64>() / x.len() as f64;
    let a: f64 = x.windows(2).map(|w| (w[0] - mu) * (w[1] - mu)).sum();
    let b: f64 = x.iter().map(|v| (v - mu) * (v - mu)).sum();
    if b > 0.0 { a / b } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random normal sequence (Box–Muller over an LCG).
    fn normals(n: usize, seed: u64) -> Vec<f64> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| (-2.0 * next().ln()).sqrt() * (std::f64::consts::TAU * next()).cos())
            .collect()
    }

    #[test]
    fn identifies_white_and_random_walk_fm() {
        let white = normals(4096, 1);
        assert_eq!(identify(&white, 2).unwrap().alpha, 0);
        let walk: Vec<f64> = white
            .iter()
            .scan(0.0, |s, w| {
                *s += w;
                Some(*s)
            })
            .collect();
        assert_eq!(identify(&walk, 2).unwrap().alpha, -2);
        // White PM: the differences of white noise.
        let pm: Vec<f64> = white.windows(2).map(|w| w[1] - w[0]).collect();
        assert_eq!(identify(&pm, 2).unwrap().alpha, 2);
        assert_eq!(identify(&white[..29], 2), None);
    }

    #[test]
    fn types_carry_forward_to_longer_tau() {
        let id = |alpha| {
            Some(NoiseId {
                alpha,
                alpha_estimate: f64::from(alpha),
                differences: 0,
                delta: 0.0,
            })
        };
        assert_eq!(
            assign_types(&[id(0), id(-1), None, id(-3), None], -2),
            vec![0, -1, -1, -2, -2]
        );
        assert_eq!(assign_types(&[None, None], -2), vec![0, 0]);
    }
}
