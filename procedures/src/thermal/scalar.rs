//! One scalar polynomial y = Σ_j a_j·(x − x0)^j (+ s·Σ_j h_j·(x − x0)^j, the hysteresis
//! polynomial of [`hysteresis_terms`] terms) by weighted least squares with
//! errors in x (effective variance), and the order criteria on it: the per-parameter order
//! selection of [`super::poly`] and the probe fit of [`super::probe`] share it.

use super::{Criterion, from_lsq};
use crate::error::Result;
use crate::sensor::NoiseSource;
use crate::sensor::lsq::fit_axis;
use nalgebra::{DMatrix, DVector};

/// Passes of the effective-variance iteration at most.
pub(crate) const MAX_PASSES: usize = 30;
/// The iteration stops when no coefficient moved by more than this fraction of its u.
pub(crate) const CONVERGED_FRACTION_OF_U: f64 = 1e-6;

/// One observation of the scalar fit.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ScalarObs {
    /// The abscissa (temperature, probe reading).
    pub x: f64,
    /// Its standard uncertainty.
    pub u_x: f64,
    /// The ordinate.
    pub y: f64,
    /// Its variance (without the x contribution).
    pub var_y: f64,
    /// The hysteresis sign s (±½, 0); used only with `with_h`.
    pub s: f64,
}

/// The result of a scalar fit.
#[derive(Clone, Debug)]
pub(crate) struct ScalarFit {
    /// a_0..a_q (then h_0.. with `with_h`).
    pub coef: DVector<f64>,
    /// Their covariance.
    pub cov: DMatrix<f64>,
    /// Σ r²/(var_y + slope²·u_x²) at the solution.
    pub chi_squared: f64,
    /// Observations minus coefficients.
    pub dof: usize,
    /// Polynomial order q.
    pub order: usize,
    /// Expansion point x0.
    pub x0: f64,
}

impl ScalarFit {
    /// The polynomial's value (hysteresis term for sign s included), its variance from the
    /// coefficients and its slope dy/dx at x.
    pub fn predict(&self, x: f64, s: f64) -> (f64, f64, f64) {
        let g = row(x - self.x0, self.order, self.coef.len() - self.order - 1, s);
        let value = g.dot(&self.coef);
        let var = (g.transpose() * &self.cov * &g)[(0, 0)];
        (value, var, slope(&self.coef, self.order, x - self.x0))
    }
}

/// The number of hysteresis coefficients of a polynomial of `order` (T1): none without
/// heating and cooling data, else `order` (h_0..h_{q−1}, the order of the slope: a play of
/// the temperature by ±h_T shifts p by ∓h_T·p'(T), a polynomial of order q − 1).
pub(crate) fn hysteresis_terms(order: usize, with_h: bool) -> usize {
    if with_h { order.max(1) } else { 0 }
}

/// The design row [1, d, d², …, d^q, s, s·d, …, s·d^(h−1)] (T1), h = `h_terms`.
pub(crate) fn row(d: f64, order: usize, h_terms: usize, s: f64) -> DVector<f64> {
    let mut r = DVector::zeros(order + 1 + h_terms);
    let mut p = 1.0;
    for j in 0..=order.max(h_terms.saturating_sub(1)) {
        if j <= order {
            r[j] = p;
        }
        if j < h_terms {
            r[order + 1 + j] = s * p;
        }
        p *= d;
    }
    r
}

/// dy/dx = Σ_j j·a_j·d^(j−1) of the polynomial part.
pub(crate) fn slope(coef: &DVector<f64>, order: usize, d: f64) -> f64 {
    let mut p = 1.0;
    let mut out = 0.0;
    for j in 1..=order {
        out += j as f64 * coef[j] * p;
        p *= d;
    }
    out
}

/// Fits the polynomial of `order` (plus h with `with_h`) with the effective variance
/// var_y + (dy/dx)²·u_x² (slope from the previous pass, 0 at the first) until converged.
pub(crate) fn fit_scalar(
    what: &'static str,
    obs: &[ScalarObs],
    x0: f64,
    order: usize,
    with_h: bool,
) -> Result<ScalarFit> {
    let h_terms = hysteresis_terms(order, with_h);
    let p = order + 1 + h_terms;
    let names: Vec<String> = (0..p)
        .map(|j| {
            if j <= order {
                format!("a{j}")
            } else {
                format!("h{}", j - order - 1)
            }
        })
        .collect();
    let design = DMatrix::from_fn(obs.len(), p, |r, c| {
        row(obs[r].x - x0, order, h_terms, obs[r].s)[c]
    });
    let y = DVector::from_iterator(obs.len(), obs.iter().map(|o| o.y));
    let mut coef = DVector::zeros(p);
    let mut passes = 0;
    loop {
        passes += 1;
        let sigma = DVector::from_iterator(
            obs.len(),
            obs.iter().map(|o| {
                let j = slope(&coef, order, o.x - x0);
                (o.var_y + j * j * o.u_x * o.u_x).sqrt()
            }),
        );
        let fit = fit_axis(what, &names, &design, &y, &sigma, NoiseSource::Given)
            .map_err(|e| from_lsq(what, e))?;
        let moved = (0..p)
            .map(|j| (fit.params[j] - coef[j]).abs() / fit.covariance[(j, j)].sqrt())
            .fold(0.0, f64::max);
        coef = fit.params;
        if moved <= CONVERGED_FRACTION_OF_U || passes >= MAX_PASSES {
            return Ok(ScalarFit {
                coef,
                cov: fit.covariance,
                chi_squared: fit.chi_squared,
                dof: fit.dof,
                order,
                x0,
            });
        }
    }
}

/// The criterion's score of `order` (lower is better); `groups` gives each observation's
/// distinct temperature, `n_groups` their number.
#[allow(clippy::too_many_arguments)]
pub(crate) fn score(
    what: &'static str,
    obs: &[ScalarObs],
    groups: &[usize],
    n_groups: usize,
    x0: f64,
    order: usize,
    with_h: bool,
    criterion: Criterion,
) -> Result<f64> {
    match criterion {
        Criterion::Bic => {
            // BIC = χ² + k·ln N, N distinct temperatures.
            let fit = fit_scalar(what, obs, x0, order, with_h)?;
            let k = (order + 1 + hysteresis_terms(order, with_h)) as f64;
            Ok(fit.chi_squared + k * (n_groups as f64).ln())
        }
        Criterion::LeaveOneTemperatureOut => {
            // Σ z², z = (y − ŷ₋g)/√(var_y + var(ŷ₋g) + slope²·u_x²) over each left-out group g.
            let mut sum = 0.0;
            for g in 0..n_groups {
                let train: Vec<ScalarObs> = obs
                    .iter()
                    .zip(groups)
                    .filter(|(_, gi)| **gi != g)
                    .map(|(o, _)| *o)
                    .collect();
                let fold_h =
                    with_h && train.iter().any(|o| o.s > 0.0) && train.iter().any(|o| o.s < 0.0);
                let fit = fit_scalar(what, &train, x0, order, fold_h)?;
                for (o, _) in obs.iter().zip(groups).filter(|(_, gi)| **gi == g) {
                    let (pred, var, j) = fit.predict(o.x, o.s);
                    sum += (o.y - pred).powi(2) / (o.var_y + var + j * j * o.u_x * o.u_x);
                }
            }
            Ok(sum)
        }
    }
}

/// Scores orders 1..=max_order and returns the chosen order (BIC: the lowest score, ties to
/// the lower order; leave-one-temperature-out: the lowest order within √(2N) of the lowest
/// score) with every order's score.
#[allow(clippy::too_many_arguments)]
pub(crate) fn select_order(
    what: &'static str,
    obs: &[ScalarObs],
    groups: &[usize],
    n_groups: usize,
    x0: f64,
    max_order: usize,
    with_h: bool,
    criterion: Criterion,
) -> Result<(usize, Vec<f64>)> {
    let mut scores = Vec::with_capacity(max_order);
    for q in 1..=max_order {
        scores.push(score(
            what, obs, groups, n_groups, x0, q, with_h, criterion,
        )?);
    }
    let best = (0..scores.len())
        .min_by(|&a, &b| scores[a].total_cmp(&scores[b]))
        .unwrap_or(0);
    let chosen = match criterion {
        Criterion::Bic => best,
        // Standardized prediction errors of an over-fitted but unbiased model are still
        // N(0, 1): the cross-validated Σ z² penalises too low an order, hardly too high a
        // one. So the lowest order within one standard deviation of the best score
        // (√(2N) for a sum of N squared z's) is taken: the "one-standard-error" rule.
        Criterion::LeaveOneTemperatureOut => {
            let tolerance = (2.0 * obs.len() as f64).sqrt();
            (0..scores.len())
                .find(|&q| scores[q] <= scores[best] + tolerance)
                .unwrap_or(best)
        }
    };
    Ok((chosen + 1, scores))
}
