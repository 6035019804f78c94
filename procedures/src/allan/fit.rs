//! The IEEE 952 model σ²(τ) = Σ C_k τ^k fitted to the octave points by generalized least
//! squares with the points' correlations, and the test of whether it fits.
//!
//! **Fit.** Non-negative generalized least squares: with the covariance Σ of the σ̂²
//! ([`super::covariance`]), Σ = D ρ D, D = diag(model_i·√(2/ν_i)), the coefficients
//! minimise (σ̂² − A C)ᵀ Σ⁻¹ (σ̂² − A C), A_ik = τ_i^k, subject to C ≥ 0. The NNLS optimum
//! is the best unconstrained fit among the subsets of terms whose coefficients all come out
//! positive, so all 31 subsets are tried (Lawson & Hanson 1974, ch. 23). The covariance of
//! the coefficients is (Aᵀ Σ⁻¹ A)⁻¹ on the chosen subset.
//!
//! **Goodness of fit.** On the logarithms, where the scatter of a variance with ν degrees of
//! freedom is nearly Gaussian and known exactly: ln(σ̂²/σ²) has mean ψ(ν/2) − ln(ν/2) and
//! variance ψ′(ν/2) (for σ̂² ~ σ²χ²_ν/ν), so with
//!
//! ```text
//!     z_i = [ln(σ̂²_i/model_i) − ψ(ν_i/2) + ln(ν_i/2)] / √ψ′(ν_i/2),   χ² = zᵀ ρ⁻¹ z
//! ```
//!
//! χ² is compared with χ²(n − p), p the fitted terms, at level [`FIT_LEVEL`]. A model that
//! fails is reported with the τ ranges whose |z| exceeds 2, and none of its terms is called
//! significant (`terms.rs` then tries the model on the curve trimmed at its ends).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::edf::chi_squared_cdf;

/// Level of the goodness-of-fit test: a true model is rejected in this fraction of
/// recordings (nominal; measured 1–1.25 %, stated as ≤ 1.5 % in `docs/noise.md`).
pub const FIT_LEVEL: f64 = 0.01;

/// z above which a coefficient is significant: one-sided 0.5 % for an absent term (nominal;
/// the measured rates are 0–2 %, stated as ≤ 2.5 % in `docs/noise.md`).
pub const SIGNIFICANCE_Z: f64 = 2.575_829_304;

/// A range of averaging times, s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TauRange {
    /// Shortest τ of the range, s.
    pub from_s: f64,
    /// Longest τ of the range, s.
    pub to_s: f64,
}

/// Whether the fitted model fits the curve (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitCheck {
    /// zᵀ ρ⁻¹ z (`None` if ρ could not be factored).
    pub chi2: Option<f64>,
    /// Degrees of freedom n − p (points less fitted terms).
    pub dof: usize,
    /// P(χ²(dof) ≥ chi2); `None` when dof = 0 (nothing left to test) or without chi2.
    pub p_value: Option<f64>,
    /// The test level.
    pub level: f64,
    /// p_value ≥ level (false when dof = 0: an untested model is not taken as fitting).
    pub fits: bool,
    /// Standardized log residual z_i of every point used, in τ order.
    pub residual_z: Vec<f64>,
    /// τ of those points, s.
    pub residual_tau_s: Vec<f64>,
    /// Where the model misses: runs of points with |z| > 2 (the worst point if the misfit
    /// is spread thin).
    pub failing: Vec<TauRange>,
    /// The τ range the model was fitted to and tested on.
    pub range: TauRange,
    /// When that is not the whole curve: the whole curve's failed check (the terms come
    /// from the trimmed range, where the model fits).
    #[serde(default)]
    pub whole_curve: Option<Box<FitCheck>>,
}

/// A fitted model.
pub(crate) struct Fitted {
    /// C_k, k = −2 … 2.
    pub c: [f64; 5],
    /// Standard uncertainties of C_k (0 where C_k = 0).
    pub u: [f64; 5],
}

/// The GLS NNLS fit of `var` (σ̂² at `tau_s`) with standard deviations `sd` and correlation
/// `rho` (k×k). `None` if no subset can be solved.
pub(crate) fn gls_nnls(
    tau_s: &[f64],
    var: &[f64],
    sd: &[f64],
    rho: &DMatrix<f64>,
) -> Option<Fitted> {
    let k = tau_s.len();
    let chol = rho.clone().cholesky()?;
    let design = DMatrix::from_fn(k, 5, |i, q| tau_s[i].powi(q as i32 - 2) / sd[i]);
    let rhs = DVector::from_fn(k, |i, _| var[i] / sd[i]);
    let a = chol.l().solve_lower_triangular(&design)?;
    let b = chol.l().solve_lower_triangular(&rhs)?;
    let mut best: Option<(f64, Fitted)> = None;
    for subset in 1u32..32 {
        let ks: Vec<usize> = (0..5).filter(|q| subset & (1 << q) != 0).collect();
        if ks.len() > k {
            continue;
        }
        let Some((coef, var_c, chi2)) = ols(&a, &b, &ks) else {
            continue;
        };
        if coef.iter().any(|c| *c <= 0.0) {
            continue;
        }
        if best.as_ref().is_none_or(|b| chi2 < b.0) {
            let mut c = [0.0; 5];
            let mut u = [0.0; 5];
            for (j, &q) in ks.iter().enumerate() {
                c[q] = coef[j];
                u[q] = var_c[j].sqrt();
            }
            best = Some((chi2, Fitted { c, u }));
        }
    }
    best.map(|(_, f)| f)
}

/// Ordinary least squares of `b` on the columns `ks` of `a`: (coefficients, their
/// variances, residual sum of squares); columns scaled to unit norm for conditioning.
fn ols(a: &DMatrix<f64>, b: &DVector<f64>, ks: &[usize]) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let cols: Vec<_> = ks.iter().map(|&q| a.column(q).into_owned()).collect();
    let norms: Vec<f64> = cols.iter().map(|c| c.norm()).collect();
    if norms.iter().any(|n| !(n.is_finite() && *n > 0.0)) {
        return None;
    }
    let x = DMatrix::from_fn(a.nrows(), ks.len(), |i, j| cols[j][i] / norms[j]);
    let normal = x.transpose() * &x;
    let inv = normal.try_inverse()?;
    let scaled = &inv * (x.transpose() * b);
    let residual = b - &x * &scaled;
    let coef = (0..ks.len()).map(|j| scaled[j] / norms[j]).collect();
    let var = (0..ks.len())
        .map(|j| inv[(j, j)] / (norms[j] * norms[j]))
        .collect();
    Some((coef, var, residual.norm_squared()))
}

/// The goodness-of-fit test of `model` (σ² at each point) against `var` (σ̂²) with the
/// points' `nu` and correlation `rho`, `params` terms fitted.
pub(crate) fn check_fit(
    tau_s: &[f64],
    var: &[f64],
    model: &[f64],
    nu: &[f64],
    rho: &DMatrix<f64>,
    params: usize,
) -> FitCheck {
    let z: Vec<f64> = (0..var.len())
        .map(|i| {
            let half = nu[i] / 2.0;
            let r = (var[i] / model[i]).ln() - digamma(half) + half.ln();
            r / trigamma(half).sqrt()
        })
        .collect();
    let dof = var.len().saturating_sub(params);
    let chi2 = rho
        .clone()
        .cholesky()
        .and_then(|c| {
            c.l()
                .solve_lower_triangular(&DVector::from_column_slice(&z))
        })
        .map(|w| w.norm_squared())
        .filter(|c| c.is_finite());
    let p_value = chi2
        .filter(|_| dof > 0)
        .map(|c| 1.0 - chi_squared_cdf(c, dof as f64));
    let fits = p_value.is_some_and(|p| p >= FIT_LEVEL);
    let mut failing = Vec::new();
    let mut run: Option<TauRange> = None;
    for (t, zi) in tau_s.iter().zip(&z) {
        if zi.abs() > 2.0 {
            run = Some(run.map_or(
                TauRange {
                    from_s: *t,
                    to_s: *t,
                },
                |r| TauRange { to_s: *t, ..r },
            ));
        } else if let Some(r) = run.take() {
            failing.push(r);
        }
    }
    failing.extend(run);
    if !fits
        && failing.is_empty()
        && let Some((t, _)) = tau_s
            .iter()
            .zip(&z)
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
    {
        failing.push(TauRange {
            from_s: *t,
            to_s: *t,
        });
    }
    FitCheck {
        chi2,
        dof,
        p_value,
        level: FIT_LEVEL,
        fits,
        residual_z: z,
        residual_tau_s: tau_s.to_vec(),
        failing,
        range: TauRange {
            from_s: tau_s.first().copied().unwrap_or(f64::NAN),
            to_s: tau_s.last().copied().unwrap_or(f64::NAN),
        },
        whole_curve: None,
    }
}

/// ψ(x), x > 0: recurrence to x ≥ 12, then the asymptotic series (Abramowitz & Stegun 6.3.18).
fn digamma(mut x: f64) -> f64 {
    let mut acc = 0.0;
    while x < 12.0 {
        acc -= 1.0 / x;
        x += 1.0;
    }
    let x2 = 1.0 / (x * x);
    acc + x.ln()
        - 0.5 / x
        - x2 * (1.0 / 12.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 252.0 - x2 / 240.0)))
}

/// ψ′(x), x > 0: recurrence to x ≥ 12, then the asymptotic series (A&S 6.4.12).
fn trigamma(mut x: f64) -> f64 {
    let mut acc = 0.0;
    while x < 12.0 {
        acc += 1.0 / (x * x);
        x += 1.0;
    }
    let x2 = 1.0 / (x * x);
    acc + 1.0 / x
        + 0.5 * x2
        + x2 / x * (1.0 / 6.0 - x2 * (1.0 / 30.0 - x2 * (1.0 / 42.0 - x2 / 30.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygamma_values() {
        // ψ(1) = −γ, ψ(1/2) = −γ − 2 ln 2, ψ′(1) = π²/6, ψ′(1/2) = π²/2.
        let gamma = 0.577_215_664_901_532_9;
        let pi2 = std::f64::consts::PI.powi(2);
        assert!((digamma(1.0) + gamma).abs() < 1e-12);
        assert!((digamma(0.5) + gamma + 2.0 * std::f64::consts::LN_2).abs() < 1e-12);
        assert!((trigamma(1.0) - pi2 / 6.0).abs() < 1e-12);
        assert!((trigamma(0.5) - pi2 / 2.0).abs() < 1e-11);
    }

    #[test]
    fn an_exact_model_fits_and_a_bump_fails_where_it_is() {
        let tau: Vec<f64> = (0..12).map(|i| 0.01 * 2f64.powi(i)).collect();
        let model: Vec<f64> = tau.iter().map(|t| 1e-6 / t).collect();
        let nu = vec![50.0; 12];
        let rho = DMatrix::identity(12, 12);
        let ok = check_fit(&tau, &model, &model, &nu, &rho, 1);
        assert!(ok.fits && ok.failing.is_empty(), "{ok:?}");
        let mut bumped = model.clone();
        for v in &mut bumped[5..8] {
            *v *= 3.0;
        }
        let bad = check_fit(&tau, &bumped, &model, &nu, &rho, 1);
        assert!(!bad.fits);
        assert_eq!(
            bad.failing,
            vec![TauRange {
                from_s: tau[5],
                to_s: tau[7]
            }]
        );
        // Nothing left to test: not taken as fitting.
        assert!(
            !check_fit(
                &tau[..1],
                &model[..1],
                &model[..1],
                &nu[..1],
                &DMatrix::identity(1, 1),
                1
            )
            .fits
        );
    }
}
