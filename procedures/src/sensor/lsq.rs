//! Weighted linear least squares for one sensor axis, with the parameter covariance.
//!
//! Each accelerometer / gyro axis is its own linear model y = A·x + e with independent
//! errors e_r of standard deviation u_r; the axes do not share parameters and their noise is
//! independent, so the full covariance is block diagonal over the axes.
//!
//! Solution (Gauss–Markov, weighted): x̂ = (AᵀWA)⁻¹AᵀW·y, C = σ²·(AᵀWA)⁻¹, W = diag(1/u²).
//! Computed on the weighted, column-equilibrated design Ã = W^½·A·D⁻¹ (D = diag of column
//! norms), so the rank test does not depend on the parameters' units: its singular values
//! (SVD) decide the rank, and the solution comes from Householder QR, Ã = Q·R:
//! x̂ = D⁻¹·R⁻¹·Qᵀ·W^½·y, C = σ²·D⁻¹·R⁻¹·R⁻ᵀ·D⁻¹, followed by one step of iterative
//! refinement on the residual. The solution used to come from the SVD's vectors; on rate
//! segments of whole revolutions (weights up to 1/(1.2e-8 rad/s)², table rates 0.5 rad/s
//! against Earth-rate columns of 7e-5 rad/s) nalgebra's SVD vectors lost the solution
//! entirely (χ² 1.8e6 where the true parameters give 5), although the singular values
//! were fine.

use super::{NoiseSource, SensorError};
use nalgebra::{DMatrix, DVector, SVD};

/// Singular values of Ã below this fraction of the largest make the fit degenerate
/// (condition number above 1e9: the positions do not determine some parameter).
const RANK_TOLERANCE: f64 = 1e-9;

/// The result of one axis's fit.
pub(crate) struct AxisFit {
    /// Parameter estimates, in the design's column order.
    pub params: DVector<f64>,
    /// Their covariance, already scaled by σ² per [`NoiseSource`].
    pub covariance: DMatrix<f64>,
    /// y − A·x̂ per observation, in the unit of y.
    pub residuals: DVector<f64>,
    /// Σ (residual/u)².
    pub chi_squared: f64,
    /// n − p.
    pub dof: usize,
}

/// Fits one axis. `names` names the design's columns (for error messages); `sigma` holds
/// the per-observation standard uncertainties (finite, > 0, checked by the callers).
pub(crate) fn fit_axis(
    what: &'static str,
    names: &[String],
    design: &DMatrix<f64>,
    y: &DVector<f64>,
    sigma: &DVector<f64>,
    noise: NoiseSource,
) -> Result<AxisFit, SensorError> {
    let (n, p) = design.shape();
    let need = match noise {
        NoiseSource::Given => p,
        NoiseSource::Residuals => p + 1,
    };
    if n < need {
        return Err(SensorError::TooFewObservations { what, got: n, need });
    }
    let mut aw = design.clone();
    let mut yw = y.clone();
    for r in 0..n {
        let w = 1.0 / sigma[r];
        aw.row_mut(r).scale_mut(w);
        yw[r] *= w;
    }
    let mut d = DVector::zeros(p);
    for j in 0..p {
        let c = aw.column(j).norm();
        if !(c.is_finite() && c > 0.0) {
            return Err(SensorError::Degenerate {
                what,
                reason: format!("no observation excites parameter {}", names[j]),
            });
        }
        d[j] = c;
        aw.column_mut(j).unscale_mut(c);
    }
    let svd = SVD::try_new(aw.clone(), true, true, f64::EPSILON, 10_000).ok_or_else(|| {
        SensorError::Degenerate {
            what,
            reason: "the singular value decomposition did not converge".into(),
        }
    })?;
    let (Some(_), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(SensorError::Degenerate {
            what,
            reason: "the singular value decomposition returned no vectors".into(),
        });
    };
    let s = &svd.singular_values;
    let s_max = s.max();
    let (j_min, s_min) = s.argmin();
    if s_min.is_nan() || s_min <= RANK_TOLERANCE * s_max {
        // The right singular vector of the smallest singular value is the parameter
        // combination the data do not see; name its largest component.
        let k = v_t.row(j_min).transpose().iamax();
        return Err(SensorError::Degenerate {
            what,
            reason: format!(
                "parameter {} is not determined by the positions (condition number {:.2e})",
                names[k],
                if s_min > 0.0 {
                    s_max / s_min
                } else {
                    f64::INFINITY
                }
            ),
        });
    }
    // The solution by QR of Ã (p ≤ n), refined once: x̃ += R⁻¹·Qᵀ·(ỹ − Ã·x̃).
    let qr = aw.clone().qr();
    let (q, r) = (qr.q(), qr.r());
    let solve = |rhs: &DVector<f64>| -> Option<DVector<f64>> {
        r.solve_upper_triangular(&(q.transpose() * rhs))
    };
    let degenerate = || SensorError::Degenerate {
        what,
        reason: "the least-squares triangle is singular".into(),
    };
    let mut z = solve(&yw).ok_or_else(degenerate)?;
    let correction = solve(&(&yw - &aw * &z)).ok_or_else(degenerate)?;
    z += correction;
    let r_inv = r.clone().try_inverse().ok_or_else(degenerate)?;
    let cov_z = &r_inv * r_inv.transpose();
    let params = z.component_div(&d);
    let mut covariance = DMatrix::from_fn(p, p, |i, j| cov_z[(i, j)] / (d[i] * d[j]));
    let residuals = y - design * &params;
    let chi_squared = residuals
        .iter()
        .zip(sigma.iter())
        .map(|(r, u)| (r / u).powi(2))
        .sum::<f64>();
    let dof = n - p;
    if noise == NoiseSource::Residuals {
        covariance *= chi_squared / dof as f64;
    }
    Ok(AxisFit {
        params,
        covariance,
        residuals,
        chi_squared,
        dof,
    })
}
