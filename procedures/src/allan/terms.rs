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
//! by non-negative generalized least squares over the curve points ([`super::fit`]), with
//! the covariance of the points under the model itself ([`super::covariance`]): first with
//! each point's own variance and no correlation, then three times with the covariance of
//! the model just fitted. Each term is read from its coefficient, B = √C₀/0.664 included:
//! that is the least-squares form of Annex C's reading of each slope at τ = 1 s or 3 s and
//! of the flat floor. Its standard uncertainty is the coefficient's from the fit's
//! covariance (value·u(C)/(2C)).
//!
//! A term is **significant** when the model fits ([`FitCheck::fits`]) and its coefficient
//! exceeds [`SIGNIFICANCE_Z`]·u(C): for a term absent from the data the estimate of C is
//! about N(0, u²) cut at 0, so that is a one-sided 0.5 % false alarm (nominal; measured 0–2 %
//! and stated as ≤ 2.5 % in `procedures/tests/allan_fit.rs` and `docs/noise.md`). A term whose coefficient the fit sets to zero is not
//! visible in the recording and reported as `None`.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::AllanPoint;
use super::covariance::{Level, model_covariance};
use super::fit::{FitCheck, Fitted, SIGNIFICANCE_Z, check_fit, gls_nnls};

/// One extracted noise term with its unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseTerm {
    /// Value in `unit`.
    pub value: f64,
    /// Standard uncertainty (k = 1) in `unit`.
    pub u: f64,
    /// Unit, e.g. "V/√Hz".
    pub unit: String,
    /// True if the model fits and the term's coefficient C exceeds 2.576·u(C) (false alarm
    /// ≤ 2.5 % for an absent term; see the module doc).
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
    /// Whether that model fits the curve (`None` on analyses stored before the test).
    #[serde(default)]
    pub fit: Option<FitCheck>,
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

/// Fewest points a trimmed fit keeps (and at least half of the curve's).
const MIN_TRIMMED_POINTS: usize = 5;

/// Fits the terms to Allan-deviation `points` of a signal in `unit`. `None` if fewer than
/// two points are usable.
///
/// If the model does not fit the whole curve, the end point with the larger |z| is dropped
/// and the model refitted, until it fits or half the points, at least
/// [`MIN_TRIMMED_POINTS`], remain: a recording
/// whose noise leaves the five-term model at one end (a Gauss–Markov floor that ends, a
/// sampling filter) still gets terms from the range the model describes. The check then
/// names the range fitted and keeps the whole curve's failure (`FitCheck::whole_curve`).
pub fn extract_terms(points: &[AllanPoint], unit: &str) -> Option<NoiseTerms> {
    let pts: Vec<&AllanPoint> = points
        .iter()
        .filter(|p| p.dev.is_finite() && p.dev > 0.0 && p.edf > 0.0 && p.tau_s > 0.0)
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let (mut fit, mut check) = fit_points(&pts)?;
    if !check.fits {
        let whole = check.clone();
        let (mut lo, mut hi) = (0, pts.len());
        let keep = MIN_TRIMMED_POINTS.max(pts.len().div_ceil(2));
        let mut last = check.clone();
        while !last.fits && hi - lo > keep {
            let z = &last.residual_z;
            if z[0].abs() >= z[z.len() - 1].abs() {
                lo += 1;
            } else {
                hi -= 1;
            }
            let Some((f, c)) = fit_points(&pts[lo..hi]) else {
                break;
            };
            last = c;
            if last.fits {
                fit = f;
                check = last.clone();
                check.whole_curve = Some(Box::new(whole.clone()));
            }
        }
    }
    let lowest = pts
        .iter()
        .min_by(|a, b| a.dev.total_cmp(&b.dev))
        .expect("at least two points");
    Some(terms_from_fit(&fit, check, unit, lowest))
}

/// The GLS fit of the model to `pts` and its goodness-of-fit check.
fn fit_points(pts: &[&AllanPoint]) -> Option<(Fitted, FitCheck)> {
    let k = pts.len();
    let tau: Vec<f64> = pts.iter().map(|p| p.tau_s).collect();
    let var: Vec<f64> = pts.iter().map(|p| p.dev * p.dev).collect();
    // The recording behind the points: rate = m/τ, n = terms + 2m − 1.
    let rate_hz = pts[0].m as f64 / pts[0].tau_s;
    let n = pts[0].n_terms + 2 * pts[0].m - 1;
    let levels: Vec<Level> = pts
        .iter()
        .map(|p| Level {
            m: p.m,
            terms: p.n_terms,
        })
        .collect();
    let model_at = |c: &[f64; 5]| -> Vec<f64> {
        tau.iter()
            .zip(&var)
            .map(|(t, v)| {
                let m: f64 = (0..5).map(|q| c[q] * t.powi(q as i32 - 2)).sum();
                if m > 0.0 { m } else { *v }
            })
            .collect()
    };
    let sd = |model: &[f64], nu: &[f64]| -> Vec<f64> {
        model
            .iter()
            .zip(nu)
            .map(|(m, n)| m * (2.0 / n).sqrt())
            .collect()
    };
    let identity = DMatrix::identity(k, k);
    let own_nu: Vec<f64> = pts.iter().map(|p| p.edf).collect();
    let mut fit = gls_nnls(&tau, &var, &sd(&var, &own_nu), &identity)?;
    let mut covariance = None;
    for _ in 0..3 {
        let Some((nu, rho)) = model_covariance(&levels, n, rate_hz, &fit.c) else {
            break;
        };
        let rho = DMatrix::from_row_slice(k, k, &rho);
        match gls_nnls(&tau, &var, &sd(&model_at(&fit.c), &nu), &rho) {
            Some(next) => fit = next,
            None => break,
        }
        covariance = Some((nu, rho));
    }
    let model = model_at(&fit.c);
    let params = fit.c.iter().filter(|c| **c > 0.0).count();
    let check = match model_covariance(&levels, n, rate_hz, &fit.c) {
        Some((nu, rho)) => {
            let rho = DMatrix::from_row_slice(k, k, &rho);
            check_fit(&tau, &var, &model, &nu, &rho, params)
        }
        None => {
            let (nu, rho) = covariance.unwrap_or((own_nu, identity));
            check_fit(&tau, &var, &model, &nu, &rho, params)
        }
    };
    Some((fit, check))
}

/// The terms in `unit` from a fit and its check; `lowest` is the curve's lowest point.
fn terms_from_fit(fit: &Fitted, check: FitCheck, unit: &str, lowest: &AllanPoint) -> NoiseTerms {
    let (c, u_c) = (fit.c, fit.u);
    // Coefficient → term: value = scale·√C, u = value·u(C)/(2C).
    let term = |q: usize, scale: f64, unit: String| -> Option<NoiseTerm> {
        (c[q] > 0.0).then(|| {
            let value = scale * c[q].sqrt();
            NoiseTerm {
                value,
                u: value * u_c[q] / (2.0 * c[q]),
                unit,
                significant: check.fits && c[q] > SIGNIFICANCE_Z * u_c[q],
            }
        })
    };
    NoiseTerms {
        quantization: term(0, 1.0 / 3f64.sqrt(), format!("{unit}·s")),
        white_density: term(1, 1.0, format!("{unit}/√Hz")),
        bias_instability: term(2, 1.0 / FLICKER_FACTOR, unit.to_owned()),
        rate_random_walk: term(3, 3f64.sqrt(), format!("{unit}/√s")),
        rate_ramp: term(4, std::f64::consts::SQRT_2, format!("{unit}/s")),
        model_coefficients: c,
        fit: Some(check),
        minimum_tau_s: lowest.tau_s,
        minimum_adev: lowest.dev,
    }
}
