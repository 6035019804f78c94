//! The thermal fit: per-temperature parameter estimates (with full covariances) in, one
//! polynomial in T per parameter (plus a hysteresis term on heating/cooling ramps) out, by
//! joint generalized least squares with errors in the temperature (module docs, T1–T3).

use super::model::{Hysteresis, THERMAL_MODEL_VERSION, ThermalModel, ThermalParameter};
use super::scalar::{self, CONVERGED_FRACTION_OF_U, MAX_PASSES, ScalarObs, hysteresis_terms};
use super::{MAX_ORDER, SAME_TEMPERATURE_C, check_covariance, distinct_groups, from_lsq};
use crate::error::{ProcedureError, Result};
use crate::sensor::NoiseSource;
use crate::sensor::lsq::fit_axis;
use crate::stats::chi_squared_quantile;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Which way the temperature was going when a point was taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Leg {
    /// At a soaked setpoint: s = 0.
    Soak,
    /// On a heating ramp: s = +½.
    Heating,
    /// On a cooling ramp: s = −½.
    Cooling,
}

impl Leg {
    /// The hysteresis sign s of (T1).
    pub fn sign(self) -> f64 {
        match self {
            Leg::Soak => 0.0,
            Leg::Heating => 0.5,
            Leg::Cooling => -0.5,
        }
    }
}

/// The n parameter estimates at one temperature.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalPoint {
    /// The indexing temperature T_i, °C.
    pub temperature_c: f64,
    /// Its standard uncertainty u_T,i, °C (≥ 0).
    pub u_temperature_c: f64,
    /// The n parameter values, in the order of [`ThermalFitConfig::parameters`].
    pub values: Vec<f64>,
    /// Their full n×n covariance Σ_i (rows), symmetric positive definite.
    pub covariance: Vec<Vec<f64>>,
    /// Soak, heating or cooling.
    pub leg: Leg,
    /// A verification point: not fitted, checked with [`super::verify_held_out`].
    pub held_out: bool,
}

/// A parameter's name and unit, as reported.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParameterName {
    /// E.g. "b_x".
    pub name: String,
    /// E.g. "m/s²"; the coefficient c_kj is in unit/°C^j.
    pub unit: String,
}

/// How the polynomial order of each parameter is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrderChoice {
    /// The same order (1..=3) for every parameter.
    Fixed(usize),
    /// Per parameter, the order 1..=`max_order` (≤ 3) that scores best on its own data.
    Select {
        /// Largest order tried; needs `max_order + 2` distinct temperatures.
        max_order: usize,
        /// The score.
        criterion: Criterion,
    },
}

impl Default for OrderChoice {
    /// Select up to a cubic by BIC.
    fn default() -> Self {
        OrderChoice::Select {
            max_order: MAX_ORDER,
            criterion: Criterion::Bic,
        }
    }
}

/// The order criterion (module docs: why BIC is the default).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// χ² + k·ln N over the N distinct temperatures.
    #[default]
    Bic,
    /// Σ of squared standardized prediction errors, each temperature left out in turn.
    LeaveOneTemperatureOut,
}

/// What to fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalFitConfig {
    /// The expansion temperature T0, °C (e.g. 20: the coefficients c_k0 are the values there).
    pub t0_c: f64,
    /// Fixed or selected orders.
    pub order: OrderChoice,
    /// Names and units of the n parameters, in the order of [`ThermalPoint::values`].
    pub parameters: Vec<ParameterName>,
    /// [`ThermalModel::evaluate`] accepts the calibrated range widened by this much on each
    /// side, °C (≥ 0; default 0).
    #[serde(default)]
    pub margin_c: f64,
}

/// Checks one point: finite temperature and u ≥ 0, n finite values, a usable covariance.
pub(crate) fn check_point(p: &ThermalPoint, n: usize, index: usize) -> Result<DMatrix<f64>> {
    let bad = |quantity, reason: String| ProcedureError::InvalidEntry {
        what: "thermal point",
        index,
        quantity,
        reason,
    };
    if !p.temperature_c.is_finite() {
        return Err(bad(
            "temperature_c",
            format!("{} is not finite", p.temperature_c),
        ));
    }
    if !(p.u_temperature_c.is_finite() && p.u_temperature_c >= 0.0) {
        return Err(bad(
            "u_temperature_c",
            format!("{} must be finite and ≥ 0", p.u_temperature_c),
        ));
    }
    if p.values.len() != n {
        return Err(bad(
            "values",
            format!(
                "{} values, expected {n} (one per parameter)",
                p.values.len()
            ),
        ));
    }
    if let Some((k, v)) = p.values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(bad("values", format!("value #{k} is {v}")));
    }
    check_covariance(&p.covariance, n, "thermal point", index)
}

pub(super) fn check_config(config: &ThermalFitConfig) -> Result<()> {
    let invalid = |field, reason| Err(ProcedureError::InvalidArgument { field, reason });
    if config.parameters.is_empty() {
        return Err(ProcedureError::Empty {
            what: "thermal fit parameters",
        });
    }
    if !config.t0_c.is_finite() {
        return invalid("t0_c", "must be finite");
    }
    if !(config.margin_c.is_finite() && config.margin_c >= 0.0) {
        return invalid("margin_c", "must be finite and ≥ 0");
    }
    let q = match config.order {
        OrderChoice::Fixed(q) => q,
        OrderChoice::Select { max_order, .. } => max_order,
    };
    if !(1..=MAX_ORDER).contains(&q) {
        return invalid("order", "polynomial orders are 1..=3");
    }
    Ok(())
}

/// Fits (T1) to the points that are not held out (module docs for the method and policies).
///
/// Errors: an unusable point (named by its index in `points` and the quantity), no fitted
/// points, too few distinct temperatures for the order (named by the parameter), no degrees
/// of freedom left, a degenerate design.
pub fn fit_thermal(points: &[ThermalPoint], config: &ThermalFitConfig) -> Result<ThermalModel> {
    check_config(config)?;
    let n = config.parameters.len();
    let (sigmas, fitted, with_h) = fitted_points(points, n)?;
    let temps: Vec<f64> = fitted.iter().map(|&i| points[i].temperature_c).collect();
    let (groups, n_groups) = distinct_groups(&temps, SAME_TEMPERATURE_C);
    let need_order = match config.order {
        OrderChoice::Fixed(q) => q,
        OrderChoice::Select { max_order, .. } => max_order,
    };
    if n_groups < need_order + 2 {
        return Err(ProcedureError::TooFewTemperatures {
            what: format!("thermal fit ({} parameters)", n),
            got: n_groups,
            need: need_order + 2,
            order: need_order,
        });
    }

    // The order of each parameter, from its own values and variances.
    let mut orders = Vec::with_capacity(n);
    let mut scores = Vec::with_capacity(n);
    for k in 0..n {
        match config.order {
            OrderChoice::Fixed(q) => {
                orders.push(q);
                scores.push(Vec::new());
            }
            OrderChoice::Select {
                max_order,
                criterion,
            } => {
                let obs: Vec<ScalarObs> = fitted
                    .iter()
                    .map(|&i| ScalarObs {
                        x: points[i].temperature_c,
                        u_x: points[i].u_temperature_c,
                        y: points[i].values[k],
                        var_y: sigmas[i][(k, k)],
                        s: points[i].leg.sign(),
                    })
                    .collect();
                let (q, s) = scalar::select_order(
                    "thermal order selection",
                    &obs,
                    &groups,
                    n_groups,
                    config.t0_c,
                    max_order,
                    with_h,
                    criterion,
                )?;
                orders.push(q);
                scores.push(s);
            }
        }
    }

    fit_layout(
        points,
        &sigmas,
        &fitted,
        config,
        Layout {
            orders,
            scores,
            with_h,
        },
        None,
    )
}

/// The fitted points (indexes into the points), their checked covariances and whether the
/// fit takes a hysteresis term: what [`fit_layout`] starts from.
pub(super) fn fitted_points(
    points: &[ThermalPoint],
    n: usize,
) -> Result<(Vec<DMatrix<f64>>, Vec<usize>, bool)> {
    let mut sigmas = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        sigmas.push(check_point(p, n, i)?);
    }
    let fitted: Vec<usize> = (0..points.len()).filter(|&i| !points[i].held_out).collect();
    if fitted.is_empty() {
        return Err(ProcedureError::Empty {
            what: "thermal points (not held out)",
        });
    }
    let with_h = fitted.iter().any(|&i| points[i].leg == Leg::Heating)
        && fitted.iter().any(|&i| points[i].leg == Leg::Cooling);
    Ok((sigmas, fitted, with_h))
}

/// Each parameter's order (with the criterion's scores) and whether there is a hysteresis
/// term: the model's columns.
pub(super) struct Layout {
    pub orders: Vec<usize>,
    pub scores: Vec<Vec<f64>>,
    pub with_h: bool,
}

/// Per point, y_i = (X_i + D_i)·c + e_i (F1 of [`super::corrected`]): the points' values
/// are what was measured, not corrected.
pub(super) struct Forward<'a> {
    pub jacobians: &'a [DMatrix<f64>],
    pub offsets: &'a [Vec<f64>],
}

/// (T1)–(T3) with the orders given, optionally with the forward model of a correction
/// (F1): the design X_i + D_i and the values y_i − e_i.
pub(super) fn fit_layout(
    points: &[ThermalPoint],
    sigmas: &[DMatrix<f64>],
    fitted: &[usize],
    config: &ThermalFitConfig,
    layout: Layout,
    forward: Option<Forward<'_>>,
) -> Result<ThermalModel> {
    let n = config.parameters.len();
    let Layout {
        orders,
        scores,
        with_h,
    } = layout;
    let temps: Vec<f64> = fitted.iter().map(|&i| points[i].temperature_c).collect();
    // Columns: parameter by parameter, c_k0..c_kq then h_k0..h_k(q−1).
    let h_terms: Vec<usize> = orders
        .iter()
        .map(|&q| hysteresis_terms(q, with_h))
        .collect();
    let width: Vec<usize> = orders
        .iter()
        .zip(&h_terms)
        .map(|(q, h)| q + 1 + h)
        .collect();
    let offsets: Vec<usize> = width
        .iter()
        .scan(0, |acc, w| {
            let o = *acc;
            *acc += w;
            Some(o)
        })
        .collect();
    let p_total: usize = width.iter().sum();
    let rows = fitted.len() * n;
    if rows <= p_total {
        return Err(ProcedureError::Degenerate {
            what: "thermal fit",
            reason: format!(
                "{rows} observations for {p_total} coefficients: no degrees of freedom left"
            ),
        });
    }
    let names: Vec<String> = (0..n)
        .flat_map(|k| {
            let name = &config.parameters[k].name;
            let q = orders[k];
            (0..width[k]).map(move |j| {
                if j <= q {
                    format!("{name} c{j}")
                } else {
                    format!("{name} h{}", j - q - 1)
                }
            })
        })
        .collect();

    let mut beta = DVector::<f64>::zeros(p_total);
    let mut passes = 0;
    let fit = loop {
        passes += 1;
        let mut xw = DMatrix::<f64>::zeros(rows, p_total);
        let mut yw = DVector::<f64>::zeros(rows);
        for (b, &i) in fitted.iter().enumerate() {
            let pt = &points[i];
            let d = pt.temperature_c - config.t0_c;
            // V_i = Σ_i + J_i·J_iᵀ·u_T² (T2), J from the previous pass.
            let jac = DVector::from_fn(n, |k, _| {
                let c = beta.rows(offsets[k], orders[k] + 1).into_owned();
                scalar::slope(&c, orders[k], d)
            });
            let v = &sigmas[i] + &jac * jac.transpose() * pt.u_temperature_c.powi(2);
            let l = nalgebra::Cholesky::new(v)
                .ok_or_else(|| ProcedureError::InvalidEntry {
                    what: "thermal point",
                    index: i,
                    quantity: "covariance",
                    reason: "not positive definite with the temperature term".into(),
                })?
                .l();
            let mut x = DMatrix::<f64>::zeros(n, p_total);
            for k in 0..n {
                let r = scalar::row(d, orders[k], h_terms[k], pt.leg.sign());
                for (j, v) in r.iter().enumerate() {
                    x[(k, offsets[k] + j)] = *v;
                }
            }
            let mut y = DVector::from_column_slice(&pt.values);
            if let Some(f) = &forward {
                x += &f.jacobians[i];
                y -= DVector::from_column_slice(&f.offsets[i]);
            }
            // Whitening by L⁻¹ turns (T3) into ordinary least squares.
            let degenerate = || ProcedureError::InvalidEntry {
                what: "thermal point",
                index: i,
                quantity: "covariance",
                reason: "singular Cholesky factor".into(),
            };
            let xl = l.solve_lower_triangular(&x).ok_or_else(degenerate)?;
            let yl = l.solve_lower_triangular(&y).ok_or_else(degenerate)?;
            xw.rows_mut(b * n, n).copy_from(&xl);
            yw.rows_mut(b * n, n).copy_from(&yl);
        }
        let ones = DVector::from_element(rows, 1.0);
        let fit = fit_axis("thermal fit", &names, &xw, &yw, &ones, NoiseSource::Given)
            .map_err(|e| from_lsq("thermal fit", e))?;
        let moved = (0..p_total)
            .map(|j| (fit.params[j] - beta[j]).abs() / fit.covariance[(j, j)].sqrt())
            .fold(0.0, f64::max);
        beta = fit.params.clone();
        if moved <= CONVERGED_FRACTION_OF_U || passes >= MAX_PASSES {
            break fit;
        }
    };

    let cov = &fit.covariance;
    let parameters = (0..n)
        .map(|k| {
            let o = offsets[k];
            let q = orders[k];
            ThermalParameter {
                name: config.parameters[k].name.clone(),
                unit: config.parameters[k].unit.clone(),
                order: q,
                coefficients: (0..=q).map(|j| beta[o + j]).collect(),
                u_coefficients: (0..=q).map(|j| cov[(o + j, o + j)].sqrt()).collect(),
                hysteresis: with_h.then(|| {
                    let h = o + q + 1;
                    Hysteresis {
                        value: beta[h],
                        u: cov[(h, h)].sqrt(),
                        higher: (1..h_terms[k]).map(|j| beta[h + j]).collect(),
                        u_higher: (1..h_terms[k])
                            .map(|j| cov[(h + j, h + j)].sqrt())
                            .collect(),
                    }
                }),
                order_scores: scores[k].clone(),
            }
        })
        .collect();
    let dof = fit.dof;
    let chi_squared = fit.chi_squared;
    let (lo, hi) = temps
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| {
            (a.min(t), b.max(t))
        });
    Ok(ThermalModel {
        version: THERMAL_MODEL_VERSION,
        t0_c: config.t0_c,
        range_c: [lo, hi],
        margin_c: config.margin_c,
        order_choice: config.order,
        parameters,
        covariance: (0..p_total)
            .map(|r| (0..p_total).map(|c| cov[(r, c)]).collect())
            .collect(),
        chi_squared,
        degrees_of_freedom: dof,
        birge_ratio: (chi_squared / dof as f64).sqrt(),
        excess_scatter: chi_squared > chi_squared_quantile(0.99, dof as f64),
        passes,
        shared_covariance: None,
        shared_u_temperature_c: 0.0,
    })
}
