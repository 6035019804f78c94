//! The model's covariance when its points were corrected by the model itself.
//!
//! On a ramp each window's estimate y_i is corrected by what its own fit makes of the
//! readings the model predicts through the window, δ_i(c) ([`super::window`], W1), and the
//! model is refitted to y_i − δ_i(c) until c stops moving. At that fixed point
//!
//! ```text
//!     Σ_i X_iᵀ·V_i⁻¹·(y_i − δ_i(c) − X_i·c) = 0                                              (T4)
//! ```
//!
//! so a change dy moves c by A⁻¹·Σ X_iᵀV_i⁻¹·dy_i with A = Σ X_iᵀ·V_i⁻¹·(X_i + D_i),
//! D_i = ∂δ_i/∂c, and
//!
//! ```text
//!     Cov(c) = A⁻¹·B·A⁻ᵀ,   B = Σ X_iᵀ·V_i⁻¹·X_i                                             (T5)
//! ```
//!
//! (B⁻¹ is the covariance [`super::fit_thermal`] reports, right only when D = 0). δ does not
//! depend on the window's own readings (only on their segments' temperatures), so V_i is
//! the point's covariance (T2) as fitted. A held-out point's residual y − δ(c) − X·c has the
//! model's share (X + D)·C·(X + D)ᵀ. A ramp's gyro corrections are hundreds of a window's
//! u, and the damped iteration some runs need to reach the fixed point says that
//! B⁻¹·Σ XᵀV⁻¹D has eigenvalues beyond −1…1. On the bench's default block the covariance
//! changed little with (T5) (the held-out windows' mean χ²/n 2.62 → 2.38); on the
//! one-parameter example of the tests the plain covariance is off by a factor 2.3.

use nalgebra::DMatrix;

use super::model::{HeldOutResidual, Hysteresis, ThermalModel, rows};
use super::poly::{ThermalPoint, check_point};
use crate::error::{ProcedureError, Result};

impl ThermalModel {
    /// The number of coefficients (the covariance's size).
    pub fn coefficient_count(&self) -> Result<usize> {
        Ok(self.layout()?.1)
    }

    /// The model with coefficient `j` (in the covariance's order: parameter by parameter,
    /// c_k0..c_kq, then h_k0, h_k1, …) moved by `by`: for the Jacobians of (T4) by finite
    /// differences. Errors: an inconsistent model, `j` out of range.
    pub fn with_coefficient_moved(&self, j: usize, by: f64) -> Result<Self> {
        let (offsets, p, _) = self.layout()?;
        if j >= p {
            return Err(ProcedureError::InvalidArgument {
                field: "coefficient index",
                reason: "beyond the model's coefficients",
            });
        }
        let mut out = self.clone();
        let k = offsets.iter().rposition(|&o| o <= j).unwrap_or(0);
        let par = &mut out.parameters[k];
        let local = j - offsets[k];
        if local <= par.order {
            par.coefficients[local] += by;
        } else if let Some(h) = &mut par.hysteresis {
            match local - par.order - 1 {
                0 => h.value += by,
                i => h.higher[i - 1] += by,
            }
        }
        Ok(out)
    }
}

fn check_jacobian(d: &DMatrix<f64>, n: usize, p: usize, index: usize) -> Result<()> {
    if d.nrows() != n || d.ncols() != p || !d.iter().all(|x| x.is_finite()) {
        return Err(ProcedureError::InvalidEntry {
            what: "thermal point correction Jacobian",
            index,
            quantity: "∂δ/∂c",
            reason: format!(
                "{}×{}, expected {n}×{p} and finite (parameters × coefficients)",
                d.nrows(),
                d.ncols()
            ),
        });
    }
    Ok(())
}

/// The model fitted to `points` whose values were corrected by δ_i(c), with `jacobians`
/// D_i = ∂δ_i/∂c (one per point, n×p; held-out points' are not used here): its coefficient
/// covariance replaced by (T5), everything else (values, χ², shared parts) as given.
/// Errors: a Jacobian of the wrong shape or not finite, an unusable point, a singular A.
pub fn with_correction_jacobians(
    model: &ThermalModel,
    points: &[ThermalPoint],
    jacobians: &[DMatrix<f64>],
) -> Result<ThermalModel> {
    let (offsets, p, _) = model.layout()?;
    let n = model.parameters.len();
    if jacobians.len() != points.len() {
        return Err(ProcedureError::InvalidArgument {
            field: "correction Jacobians",
            reason: "not one per point",
        });
    }
    let mut a = DMatrix::<f64>::zeros(p, p);
    let mut b = DMatrix::<f64>::zeros(p, p);
    for (i, (pt, d)) in points.iter().zip(jacobians).enumerate() {
        if pt.held_out {
            continue;
        }
        check_jacobian(d, n, p, i)?;
        let sigma = check_point(pt, n, i)?;
        let (_, x, slopes, _) = model.at(pt.temperature_c, pt.leg.sign(), &offsets, p);
        let v = sigma + &slopes * slopes.transpose() * pt.u_temperature_c.powi(2);
        let chol = nalgebra::Cholesky::new(v).ok_or_else(|| ProcedureError::InvalidEntry {
            what: "thermal point",
            index: i,
            quantity: "covariance",
            reason: "not positive definite with the temperature term".into(),
        })?;
        let vx = chol.solve(&x);
        b += x.transpose() * &vx;
        a += vx.transpose() * (&x + d);
    }
    let singular = || ProcedureError::Degenerate {
        what: "thermal fit with window corrections",
        reason: "Σ XᵀV⁻¹(X + D) is singular: the corrections undo the fit".into(),
    };
    let a_inv = a.try_inverse().ok_or_else(singular)?;
    let cov = &a_inv * b * a_inv.transpose();
    let cov = (&cov + cov.transpose()) * 0.5;
    if !cov.iter().all(|x| x.is_finite()) || (0..p).any(|j| cov[(j, j)] <= 0.0) {
        return Err(singular());
    }
    let mut out = model.clone();
    let u = |j: usize| cov[(j, j)].sqrt();
    for (k, par) in out.parameters.iter_mut().enumerate() {
        let o = offsets[k];
        par.u_coefficients = (0..=par.order).map(|j| u(o + j)).collect();
        if let Some(h) = &mut par.hysteresis {
            let at = o + par.order + 1;
            *h = Hysteresis {
                u: u(at),
                u_higher: (1..h.terms()).map(|j| u(at + j)).collect(),
                ..h.clone()
            };
        }
    }
    out.covariance = rows(&cov);
    Ok(out)
}

/// [`super::verify_held_out`] for points corrected by δ(c) with `jacobians` D_i (one per
/// point; only the held-out points' are used): the model's share (X + D)·C·(X + D)ᵀ. Like
/// it, a held-out point beyond the usable range has no residual.
pub fn verify_held_out_corrected(
    model: &ThermalModel,
    points: &[ThermalPoint],
    jacobians: &[DMatrix<f64>],
) -> Result<Vec<HeldOutResidual>> {
    let p = model.coefficient_count()?;
    let n = model.parameters.len();
    if jacobians.len() != points.len() {
        return Err(ProcedureError::InvalidArgument {
            field: "correction Jacobians",
            reason: "not one per point",
        });
    }
    points
        .iter()
        .zip(jacobians)
        .enumerate()
        .filter(|(_, (pt, _))| pt.held_out && model.covers(pt.temperature_c))
        .map(|(i, (pt, d))| {
            check_jacobian(d, n, p, i)?;
            model.residual_with(pt, i, Some(d))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::thermal::{Leg, OrderChoice, ParameterName, ThermalFitConfig, fit_thermal};
    use rand::prelude::*;
    use rand_distr::StandardNormal;

    const C_TRUE: [f64; 2] = [0.3, -0.02];
    const U_Y: f64 = 0.01;

    /// δ_i(c) = D_i·c, as different from X_i as a window's correction is from its index.
    fn jacobian(i: usize, d_c: f64) -> DMatrix<f64> {
        DMatrix::from_row_slice(1, 2, &[0.4 + 0.3 * (i as f64).sin(), 0.6 * d_c])
    }

    fn points(rng: &mut StdRng) -> Vec<ThermalPoint> {
        (0..12)
            .map(|i| {
                let t = -40.0 + 9.0 * i as f64;
                let d = t - 20.0;
                // y = (X + D)·c + e: what the window measured, before its correction.
                let x = DMatrix::from_row_slice(1, 2, &[1.0, d]);
                let c = nalgebra::DVector::from_column_slice(&C_TRUE);
                let y = ((x + jacobian(i, d)) * c)[0] + U_Y * rng.sample::<f64, _>(StandardNormal);
                ThermalPoint {
                    temperature_c: t,
                    u_temperature_c: 0.0,
                    values: vec![y],
                    covariance: vec![vec![U_Y * U_Y]],
                    leg: Leg::Soak,
                    held_out: i == 5,
                }
            })
            .collect()
    }

    /// Fit, correct by δ(c), refit, as the station does with a ramp's windows.
    fn fit_corrected(raw: &[ThermalPoint]) -> (ThermalModel, Vec<ThermalPoint>) {
        let config = ThermalFitConfig {
            t0_c: 20.0,
            order: OrderChoice::Fixed(1),
            parameters: vec![ParameterName {
                name: "b".into(),
                unit: "1".into(),
            }],
            margin_c: 0.0,
        };
        let mut corrected = raw.to_vec();
        let mut model = fit_thermal(&corrected, &config).unwrap();
        for _ in 0..200 {
            let c = nalgebra::DVector::from_column_slice(&model.parameters[0].coefficients);
            for (i, (p, r)) in corrected.iter_mut().zip(raw).enumerate() {
                let d = r.temperature_c - 20.0;
                p.values[0] = r.values[0] - (jacobian(i, d) * &c)[0];
            }
            model = fit_thermal(&corrected, &config).unwrap();
        }
        (model, corrected)
    }

    fn z2(model: &ThermalModel) -> f64 {
        let c = DMatrix::from_fn(2, 2, |r, k| model.covariance[r][k]);
        let e = nalgebra::DVector::from_column_slice(&model.parameters[0].coefficients)
            - nalgebra::DVector::from_column_slice(&C_TRUE);
        e.dot(&c.cholesky().unwrap().solve(&e)) / 2.0
    }

    /// Over 400 seeds the coefficients' mean χ²/2 against the truth is 1 within 3.5σ
    /// (σ = 1/√400) with (T5); with the plain fit's covariance it is far off (0.44 here: the
    /// corrections shrink the fit's response to the data by (I + H·D)⁻¹).
    #[test]
    fn the_sandwich_covariance_is_honest_where_the_plain_one_is_not() {
        let (mut plain, mut sandwich, mut held) = (0.0, 0.0, 0.0);
        let m = 400;
        for seed in 0..m {
            let mut rng = StdRng::seed_from_u64(seed);
            let raw = points(&mut rng);
            let (model, corrected) = fit_corrected(&raw);
            let d: Vec<DMatrix<f64>> = corrected
                .iter()
                .enumerate()
                .map(|(i, p)| jacobian(i, p.temperature_c - 20.0))
                .collect();
            plain += z2(&model);
            let honest = with_correction_jacobians(&model, &corrected, &d).unwrap();
            sandwich += z2(&honest);
            let r = verify_held_out_corrected(&honest, &corrected, &d).unwrap();
            held += r[0].chi_squared;
        }
        let (plain, sandwich, held) = (plain / m as f64, sandwich / m as f64, held / m as f64);
        let tol = 3.5 / (m as f64).sqrt();
        assert!(
            (sandwich - 1.0).abs() < tol,
            "with (T5): mean χ²/2 {sandwich}"
        );
        assert!((plain - 1.0).abs() > 2.0 * tol, "plain: mean χ²/2 {plain}");
        assert!(
            (held - 1.0).abs() < 3.5 * (2.0 / m as f64).sqrt(),
            "held out: {held}"
        );
    }

    #[test]
    fn a_coefficient_moves_where_the_covariance_puts_it_and_a_bad_jacobian_is_refused() {
        let mut rng = StdRng::seed_from_u64(1);
        let raw = points(&mut rng);
        let (model, corrected) = fit_corrected(&raw);
        let moved = model.with_coefficient_moved(1, 0.5).unwrap();
        assert_eq!(
            moved.parameters[0].coefficients[1],
            model.parameters[0].coefficients[1] + 0.5
        );
        assert!(model.with_coefficient_moved(2, 0.5).is_err());
        let mut d: Vec<DMatrix<f64>> = vec![DMatrix::zeros(1, 2); corrected.len()];
        d[3] = DMatrix::zeros(1, 3);
        let err = with_correction_jacobians(&model, &corrected, &d).unwrap_err();
        assert!(err.to_string().contains("3"), "{err}");
        assert!(with_correction_jacobians(&model, &corrected, &d[1..]).is_err());
    }
}
