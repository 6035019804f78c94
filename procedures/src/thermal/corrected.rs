//! The thermal fit of points whose measurement depends on the model itself: a ramp's
//! windows.
//!
//! On a ramp each window's estimate y_i is biased by the parameters' change through the
//! window, δ_i(c): what the window's own fit makes of the readings the model predicts at
//! every segment's temperature ([`super::window`], W1). δ_i is affine in the coefficients c
//! (the window's fit is linear in its readings, the readings linear in p(T), p linear in c),
//! δ_i(c) = D_i·c + e_i, so what the window measured is modelled forward as
//!
//! ```text
//!     y_i = X_i·c + δ_i(c) + ε_i = (X_i + D_i)·c + e_i + ε_i,    ε_i ~ (0, V_i)            (F1)
//! ```
//!
//! (X_i the point's design at its index T_i, V_i its covariance with the temperature term,
//! T2). [`fit_thermal_forward`] solves (F1) by the same generalized least squares as
//! [`super::fit_thermal`] with the design X_i + D_i and the values y_i − e_i: the estimate
//! is Gauss–Markov for (F1), its covariance ((X + D)ᵀV⁻¹(X + D))⁻¹, and no iteration to a
//! fixed point is needed. (Refitting to y_i − δ_i(ĉ) until ĉ stops moving, as the station
//! did before, reaches a different, inefficient estimate — Σ XᵀV⁻¹(y − δ(c) − Xc) = 0 —
//! whose covariance is a sandwich and whose iteration diverges when Σ XᵀV⁻¹D is large: a
//! ramp's gyro corrections are hundreds of a window's u.) The points stored are
//! y_i − δ_i(ĉ), the parameters at T_i; a held-out point's residual y − δ(ĉ) − X·ĉ has the
//! model's share (X + D)·C·(X + D)ᵀ ([`verify_held_out_corrected`]).

use nalgebra::DMatrix;

use super::model::{HeldOutResidual, ThermalModel};
use super::poly::{
    Forward, Layout, ThermalFitConfig, ThermalPoint, check_config, fit_layout, fitted_points,
};
use crate::error::{ProcedureError, Result};

impl ThermalModel {
    /// The number of coefficients (the covariance's size).
    pub fn coefficient_count(&self) -> Result<usize> {
        Ok(self.layout()?.1)
    }

    /// All coefficients in the covariance's order (parameter by parameter, c_k0..c_kq, then
    /// h_k0, h_k1, …).
    pub fn coefficient_vector(&self) -> Result<Vec<f64>> {
        self.layout()?;
        Ok(self
            .parameters
            .iter()
            .flat_map(|par| {
                let h = par
                    .hysteresis
                    .iter()
                    .flat_map(|h| std::iter::once(h.value).chain(h.higher.iter().copied()));
                par.coefficients
                    .iter()
                    .copied()
                    .chain(h)
                    .collect::<Vec<_>>()
            })
            .collect())
    }

    /// The model with coefficient `j` (in the covariance's order: parameter by parameter,
    /// c_k0..c_kq, then h_k0, h_k1, …) moved by `by`: for the Jacobians D_i of (F1) by finite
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

/// Fits (F1) to `points` (their values y_i as measured, not corrected) with the columns of
/// `layout` (each parameter's order and hysteresis term: e.g. a model fitted with
/// [`super::fit_thermal`] first), `jacobians` D_i and `offsets` e_i, one per point (n×p and
/// n; held-out points' are not used). The model's order scores are `layout`'s.
///
/// Errors: an unusable point or configuration, a layout that does not fit the points (its
/// parameters, or a hysteresis term without both legs among the fitted points), a Jacobian
/// or offset of the wrong shape or not finite (named by its point), the fit's own.
pub fn fit_thermal_forward(
    points: &[ThermalPoint],
    config: &ThermalFitConfig,
    layout: &ThermalModel,
    jacobians: &[DMatrix<f64>],
    offsets: &[Vec<f64>],
) -> Result<ThermalModel> {
    check_config(config)?;
    let (_, p, _) = layout.layout()?;
    let n = config.parameters.len();
    let (sigmas, fitted, with_h) = fitted_points(points, n)?;
    let names_match = layout.parameters.len() == n
        && layout
            .parameters
            .iter()
            .zip(&config.parameters)
            .all(|(a, b)| a.name == b.name);
    let h_match = layout
        .parameters
        .iter()
        .all(|par| par.hysteresis.is_some() == with_h);
    if !names_match || !h_match {
        return Err(ProcedureError::InvalidArgument {
            field: "forward thermal fit layout",
            reason: "not the configuration's parameters, or a hysteresis term the points' \
                     legs do not allow",
        });
    }
    if jacobians.len() != points.len() || offsets.len() != points.len() {
        return Err(ProcedureError::InvalidArgument {
            field: "correction Jacobians and offsets",
            reason: "not one of each per point",
        });
    }
    for &i in &fitted {
        check_jacobian(&jacobians[i], n, p, i)?;
        if offsets[i].len() != n || !offsets[i].iter().all(|x| x.is_finite()) {
            return Err(ProcedureError::InvalidEntry {
                what: "thermal point correction offset",
                index: i,
                quantity: "e",
                reason: format!("{} values, expected {n} finite", offsets[i].len()),
            });
        }
    }
    fit_layout(
        points,
        &sigmas,
        &fitted,
        config,
        Layout {
            orders: layout.parameters.iter().map(|par| par.order).collect(),
            scores: layout
                .parameters
                .iter()
                .map(|par| par.order_scores.clone())
                .collect(),
            with_h,
        },
        Some(Forward { jacobians, offsets }),
    )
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

    fn config() -> ThermalFitConfig {
        ThermalFitConfig {
            t0_c: 20.0,
            order: OrderChoice::Fixed(1),
            parameters: vec![ParameterName {
                name: "b".into(),
                unit: "1".into(),
            }],
            margin_c: 0.0,
        }
    }

    /// D_i of every point, and e_i = 0.
    fn forward_terms(raw: &[ThermalPoint]) -> (Vec<DMatrix<f64>>, Vec<Vec<f64>>) {
        let d = raw
            .iter()
            .enumerate()
            .map(|(i, p)| jacobian(i, p.temperature_c - 20.0))
            .collect();
        (d, vec![vec![0.0]; raw.len()])
    }

    /// Fit, correct by δ(c), refit until c stops moving: the fixed point the station
    /// iterated to before (F1).
    fn fit_fixed_point(raw: &[ThermalPoint]) -> ThermalModel {
        let mut corrected = raw.to_vec();
        let mut model = fit_thermal(&corrected, &config()).unwrap();
        for _ in 0..200 {
            let c = nalgebra::DVector::from_column_slice(&model.parameters[0].coefficients);
            for (i, (p, r)) in corrected.iter_mut().zip(raw).enumerate() {
                let d = r.temperature_c - 20.0;
                p.values[0] = r.values[0] - (jacobian(i, d) * &c)[0];
            }
            model = fit_thermal(&corrected, &config()).unwrap();
        }
        model
    }

    fn z2(model: &ThermalModel) -> f64 {
        let c = DMatrix::from_fn(2, 2, |r, k| model.covariance[r][k]);
        let e = nalgebra::DVector::from_column_slice(&model.parameters[0].coefficients)
            - nalgebra::DVector::from_column_slice(&C_TRUE);
        e.dot(&c.cholesky().unwrap().solve(&e)) / 2.0
    }

    /// Over 400 seeds the forward fit's coefficients read mean χ²/2 = 1 against the truth
    /// within 3.5σ (σ = 1/√400), and so does the held-out point's residual (χ²/1, σ = √(2/400));
    /// the fixed point of correct-and-refit with its plain covariance is far off (the
    /// corrections shrink its response to the data by (I + H·D)⁻¹).
    #[test]
    fn the_forward_fit_is_honest_where_the_corrected_refit_is_not() {
        let (mut plain, mut forward, mut held) = (0.0, 0.0, 0.0);
        let m = 400;
        for seed in 0..m {
            let mut rng = StdRng::seed_from_u64(seed);
            let raw = points(&mut rng);
            plain += z2(&fit_fixed_point(&raw));
            let layout = fit_thermal(&raw, &config()).unwrap();
            let (d, e) = forward_terms(&raw);
            let model = fit_thermal_forward(&raw, &config(), &layout, &d, &e).unwrap();
            forward += z2(&model);
            // The stored points: y − δ(ĉ).
            let c = nalgebra::DVector::from_column_slice(&model.parameters[0].coefficients);
            let corrected: Vec<ThermalPoint> = raw
                .iter()
                .zip(&d)
                .map(|(p, d)| ThermalPoint {
                    values: vec![p.values[0] - (d * &c)[0]],
                    ..p.clone()
                })
                .collect();
            let r = verify_held_out_corrected(&model, &corrected, &d).unwrap();
            held += r[0].chi_squared;
        }
        let (plain, forward, held) = (plain / m as f64, forward / m as f64, held / m as f64);
        let tol = 3.5 / (m as f64).sqrt();
        eprintln!(
            "over {m} seeds: forward fit mean χ²/2 {forward:.3}, corrected refit {plain:.3}, \
             held-out residual χ² {held:.3}"
        );
        assert!((forward - 1.0).abs() < tol, "forward: mean χ²/2 {forward}");
        assert!(
            (plain - 1.0).abs() > 2.0 * tol,
            "fixed point: mean χ²/2 {plain}"
        );
        assert!(
            (held - 1.0).abs() < 3.5 * (2.0 / m as f64).sqrt(),
            "held out: {held}"
        );
    }

    /// With D = 0 and e = 0 the forward fit is the plain fit.
    #[test]
    fn without_a_correction_the_forward_fit_is_the_plain_one() {
        let mut rng = StdRng::seed_from_u64(3);
        let raw = points(&mut rng);
        let plain = fit_thermal(&raw, &config()).unwrap();
        let d = vec![DMatrix::zeros(1, 2); raw.len()];
        let e = vec![vec![0.0]; raw.len()];
        let forward = fit_thermal_forward(&raw, &config(), &plain, &d, &e).unwrap();
        for (a, b) in forward.parameters[0]
            .coefficients
            .iter()
            .zip(&plain.parameters[0].coefficients)
        {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        assert!((forward.chi_squared - plain.chi_squared).abs() < 1e-9);
    }

    #[test]
    fn a_coefficient_moves_where_the_covariance_puts_it_and_a_bad_jacobian_is_refused() {
        let mut rng = StdRng::seed_from_u64(1);
        let raw = points(&mut rng);
        let model = fit_thermal(&raw, &config()).unwrap();
        let moved = model.with_coefficient_moved(1, 0.5).unwrap();
        assert_eq!(
            moved.parameters[0].coefficients[1],
            model.parameters[0].coefficients[1] + 0.5
        );
        assert!(model.with_coefficient_moved(2, 0.5).is_err());
        let (mut d, mut e) = forward_terms(&raw);
        d[3] = DMatrix::zeros(1, 3);
        let err = fit_thermal_forward(&raw, &config(), &model, &d, &e).unwrap_err();
        assert!(err.to_string().contains("3"), "{err}");
        assert!(fit_thermal_forward(&raw, &config(), &model, &d[1..], &e[1..]).is_err());
        let (d, _) = forward_terms(&raw);
        e[2] = vec![f64::NAN];
        let err = fit_thermal_forward(&raw, &config(), &model, &d, &e).unwrap_err();
        assert!(err.to_string().contains("2"), "{err}");
    }
}
