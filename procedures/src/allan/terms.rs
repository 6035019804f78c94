//! IEEE Std 952-1997 Annex C noise terms from an Allan-deviation curve.
//!
//! For a rate-like signal of unit `u` (volts for a channel) the Allan variance of the five
//! classic processes adds (IEEE 952 C.1–C.5, C.2 eq. C.19 ff.):
//!
//! ```text
//!     σ²(τ) = 3Q²/τ²  +  N²/τ  +  (2 ln2/π)·B²  +  K²τ/3  +  R²τ²/2
//!              Q: quantization, slope −1, Q = step/√12 of the integrated output   [u·s]
//!              N: white-noise density (angle/velocity random walk), slope −½,
//!                 σ(1 s) = N                                                    [u/√Hz = u·√s]
//!              B: bias instability (flicker), flat, σ = 0.664·B at the minimum       [u]
//!              K: rate random walk, slope +½, σ(3 s) = K                             [u/√s = u·√Hz/… ]
//!              R: rate ramp, slope +1, σ = R·τ/√2                                   [u/s]
//! ```
//!
//! N is a *density*: the standard deviation of one sample of white noise at rate f is
//! N·√f (discrete), not N. The coefficients C_k of σ² = Σ C_k τ^k (k = −2 … 2) are fitted
//! by weighted non-negative least squares over the curve points (weights ν/(2σ⁴), the
//! variance of σ̂² being 2σ⁴/ν, re-weighted twice with the fitted model), and each term is
//! read from its coefficient. That is the least-squares form of Annex C's reading of each
//! slope at τ = 1 s or 3 s. B alone is read, as in Annex C, on the flat part of the curve
//! (σ/0.664 at its lowest flat point), since a real floor is only flicker-like and the
//! fitted C₀ then absorbs too little of it.
//! A term whose coefficient the fit sets to zero is not visible in the recording and
//! reported as `None`. The standard uncertainty of each
//! coefficient comes from the fit's covariance (the chi-squared EDF of every point); the
//! correlation between octave points is ignored there, so it is multiplied by √2.

use serde::{Deserialize, Serialize};

use super::AllanPoint;

/// One extracted noise term with its unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseTerm {
    /// Value in `unit`.
    pub value: f64,
    /// Standard uncertainty (k = 1) in `unit`.
    pub u: f64,
    /// Unit, e.g. "V/√Hz".
    pub unit: String,
    /// True if the term is significant (value > 2u).
    pub significant: bool,
}

/// The IEEE 952 terms of one channel; `None` where not visible.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NoiseTerms {
    /// Quantization Q (rms quantization of the integrated signal, step/√12), u·s.
    pub quantization: Option<NoiseTerm>,
    /// White-noise density N (random walk of the integral), u/√Hz.
    pub white_density: Option<NoiseTerm>,
    /// Bias instability B, u.
    pub bias_instability: Option<NoiseTerm>,
    /// Rate random walk K, u/√s.
    pub rate_random_walk: Option<NoiseTerm>,
    /// Rate ramp R, u/s.
    pub rate_ramp: Option<NoiseTerm>,
    /// The fitted model σ²(τ) = Σ C_k τ^k, coefficients for k = −2, −1, 0, 1, 2.
    pub model_coefficients: [f64; 5],
    /// τ of the lowest point of the measured curve, s.
    pub minimum_tau_s: f64,
    /// The Allan deviation there, u.
    pub minimum_adev: f64,
}

impl NoiseTerms {
    /// The fitted model's Allan deviation at `tau_s` (may extrapolate beyond the curve).
    pub fn model_adev(&self, tau_s: f64) -> f64 {
        self.model_coefficients
            .iter()
            .zip(-2i32..=2)
            .map(|(c, k)| c * tau_s.powi(k))
            .sum::<f64>()
            .max(0.0)
            .sqrt()
    }

    /// The terms as (symbol, term) pairs, in the order Q, N, B, K, R.
    pub fn named(&self) -> [(&'static str, Option<&NoiseTerm>); 5] {
        [
            ("Q", self.quantization.as_ref()),
            ("N", self.white_density.as_ref()),
            ("B", self.bias_instability.as_ref()),
            ("K", self.rate_random_walk.as_ref()),
            ("R", self.rate_ramp.as_ref()),
        ]
    }
}

/// (2 ln 2/π)^½ = 0.664, the flicker floor factor (IEEE 952 C.3).
pub const FLICKER_FACTOR: f64 = 0.664_282_3;

/// Fits the terms to Allan-deviation `points` of a signal in `unit`. `None` if fewer than
/// two points are usable.
pub fn extract_terms(points: &[AllanPoint], unit: &str) -> Option<NoiseTerms> {
    let pts: Vec<&AllanPoint> = points
        .iter()
        .filter(|p| p.dev.is_finite() && p.dev > 0.0 && p.edf > 0.0)
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let mut weights_var: Vec<f64> = pts.iter().map(|p| p.dev * p.dev).collect();
    let mut fit = nnls_fit(&pts, &weights_var)?;
    for _ in 0..2 {
        weights_var = pts
            .iter()
            .zip(&weights_var)
            .map(|(p, old)| {
                let model: f64 = (0..5).map(|k| fit.0[k] * p.tau_s.powi(k as i32 - 2)).sum();
                if model > 0.0 { model } else { *old }
            })
            .collect();
        fit = nnls_fit(&pts, &weights_var)?;
    }
    let (c, u_c) = fit;
    // Coefficient → term: value = scale·√C, u = value·u(C)/(2C), √2 for octave correlation.
    let term = |k: usize, scale: f64, unit: String| -> Option<NoiseTerm> {
        (c[k] > 0.0).then(|| {
            let value = scale * c[k].sqrt();
            let u = value * std::f64::consts::SQRT_2 * u_c[k] / (2.0 * c[k]);
            NoiseTerm {
                value,
                u,
                unit,
                significant: value > 2.0 * u,
            }
        })
    };
    let lowest = pts
        .iter()
        .min_by(|a, b| a.dev.total_cmp(&b.dev))
        .expect("at least two points");
    let bias_instability = read_floor(&pts).map(|p| {
        let value = p.dev / FLICKER_FACTOR;
        let u = value / (2.0 * p.edf).sqrt();
        NoiseTerm {
            value,
            u,
            unit: unit.to_owned(),
            significant: value > 2.0 * u,
        }
    });
    Some(NoiseTerms {
        quantization: term(0, 1.0 / 3f64.sqrt(), format!("{unit}·s")),
        white_density: term(1, 1.0, format!("{unit}/√Hz")),
        bias_instability,
        rate_random_walk: term(3, 3f64.sqrt(), format!("{unit}/√s")),
        rate_ramp: term(4, std::f64::consts::SQRT_2, format!("{unit}/s")),
        model_coefficients: c,
        minimum_tau_s: lowest.tau_s,
        minimum_adev: lowest.dev,
    })
}

/// The flat part of the curve (IEEE 952 C.3): the lowest point whose log-log slopes to
/// both neighbours are within ±0.25 and each significantly (2u) away from −½ and +½, with
/// u(slope) = √(1/(2ν_a) + 1/(2ν_b))/ln(τ_b/τ_a) from the EDFs. `None` if the curve never
/// flattens (e.g. white noise only). Where other terms still contribute there, B = σ/0.664
/// reads high (an upper bound). The u of B is that point's u(σ̂)/σ ≈ 1/√(2ν).
fn read_floor<'a>(pts: &[&'a AllanPoint]) -> Option<&'a AllanPoint> {
    let flat = |a: &AllanPoint, b: &AllanPoint| {
        let ratio = (b.tau_s / a.tau_s).ln();
        let slope = (b.dev / a.dev).ln() / ratio;
        let u = (0.5 / a.edf + 0.5 / b.edf).sqrt() / ratio;
        slope.abs() <= 0.25 && (slope + 0.5).abs() > 2.0 * u && (slope - 0.5).abs() > 2.0 * u
    };
    pts.windows(3)
        .filter(|w| flat(w[0], w[1]) && flat(w[1], w[2]))
        .map(|w| w[1])
        .min_by(|a, b| a.dev.total_cmp(&b.dev))
}

/// Weighted non-negative least squares of σ̂² = Σ C_k τ^k; `var_i` is the σ² used in the
/// weight of point i. Returns (C, u(C)). The NNLS optimum is the best unconstrained fit
/// among the subsets of terms whose coefficients all come out positive, so all 31 subsets
/// are tried.
fn nnls_fit(pts: &[&AllanPoint], var_i: &[f64]) -> Option<([f64; 5], [f64; 5])> {
    let mut best: Option<(f64, [f64; 5], [f64; 5])> = None;
    for subset in 1u32..32 {
        let ks: Vec<usize> = (0..5).filter(|k| subset & (1 << k) != 0).collect();
        if ks.len() > pts.len() {
            continue;
        }
        let Some((coef, cov_diag, chi2)) = weighted_lsq(pts, var_i, &ks) else {
            continue;
        };
        if coef.iter().any(|c| *c <= 0.0) {
            continue;
        }
        if best.as_ref().is_none_or(|b| chi2 < b.0) {
            let mut c = [0.0; 5];
            let mut u = [0.0; 5];
            for (j, &k) in ks.iter().enumerate() {
                c[k] = coef[j];
                u[k] = cov_diag[j].sqrt();
            }
            best = Some((chi2, c, u));
        }
    }
    best.map(|(_, c, u)| (c, u))
}

/// Unconstrained weighted least squares on the terms `ks`: (coefficients, variances, χ²).
fn weighted_lsq(
    pts: &[&AllanPoint],
    var_i: &[f64],
    ks: &[usize],
) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let p = ks.len();
    // Rows scaled by √w = √(ν/2)/σ²; columns scaled to unit norm for conditioning.
    let rows: Vec<(Vec<f64>, f64)> = pts
        .iter()
        .zip(var_i)
        .map(|(pt, v)| {
            let sw = (pt.edf / 2.0).sqrt() / v;
            let a = ks
                .iter()
                .map(|&k| sw * pt.tau_s.powi(k as i32 - 2))
                .collect();
            (a, sw * pt.dev * pt.dev)
        })
        .collect();
    let norms: Vec<f64> = (0..p)
        .map(|j| rows.iter().map(|r| r.0[j] * r.0[j]).sum::<f64>().sqrt())
        .collect();
    if norms.iter().any(|n| !(n.is_finite() && *n > 0.0)) {
        return None;
    }
    let mut ata = vec![vec![0.0; p]; p];
    let mut atb = vec![0.0; p];
    for (a, b) in &rows {
        for i in 0..p {
            atb[i] += a[i] / norms[i] * b;
            for j in 0..p {
                ata[i][j] += a[i] / norms[i] * a[j] / norms[j];
            }
        }
    }
    let inv = invert(ata)?;
    let scaled: Vec<f64> = (0..p)
        .map(|i| (0..p).map(|j| inv[i][j] * atb[j]).sum())
        .collect();
    let coef: Vec<f64> = (0..p).map(|i| scaled[i] / norms[i]).collect();
    let var: Vec<f64> = (0..p).map(|i| inv[i][i] / (norms[i] * norms[i])).collect();
    let chi2 = rows
        .iter()
        .map(|(a, b)| {
            let r = b - a.iter().zip(&coef).map(|(x, c)| x * c).sum::<f64>();
            r * r
        })
        .sum();
    Some((coef, var, chi2))
}

/// Inverse of a small symmetric positive matrix by Gauss–Jordan with partial pivoting.
fn invert(mut a: Vec<Vec<f64>>) -> Option<Vec<Vec<f64>>> {
    let p = a.len();
    let mut inv: Vec<Vec<f64>> = (0..p)
        .map(|i| (0..p).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    for col in 0..p {
        let pivot = (col..p).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        inv.swap(col, pivot);
        let d = a[col][col];
        for j in 0..p {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for i in 0..p {
            if i != col {
                let f = a[i][col];
                for j in 0..p {
                    a[i][j] -= f * a[col][j];
                    inv[i][j] -= f * inv[col][j];
                }
            }
        }
    }
    Some(inv)
}
