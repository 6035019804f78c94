//! The fitted temperature model: evaluation at a temperature (values, covariance, slopes),
//! compensated residuals of a point, and the verification of held-out points.

use super::poly::{Leg, OrderChoice, ThermalPoint, check_point};
use super::scalar;
use crate::error::{ProcedureError, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The serialized form's version ([`ThermalModel::version`]). Version 2 added the
/// hysteresis' change with temperature ([`Hysteresis::higher`]); a version-1 model (a
/// constant hysteresis) still loads and evaluates.
pub const THERMAL_MODEL_VERSION: u32 = 2;

/// A fitted hysteresis h_k(T) = h_k0 + h_k1·(T − T0) + … (heating minus cooling), in the
/// parameter's unit (module docs of [`super`], "Hysteresis").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hysteresis {
    /// h_k0, the hysteresis at T0.
    pub value: f64,
    /// Its standard uncertainty.
    pub u: f64,
    /// h_k1, h_k2, …, in unit/°C^j (empty: a constant hysteresis, as every version-1 model).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub higher: Vec<f64>,
    /// Their standard uncertainties.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub u_higher: Vec<f64>,
}

impl Hysteresis {
    /// The number of coefficients, h_k0 included.
    pub fn terms(&self) -> usize {
        1 + self.higher.len()
    }

    /// h_k at `t_c` for a model expanded about `t0_c` (no uncertainty: that needs the
    /// model's covariance, [`ThermalModel::evaluate_on`]).
    pub fn at(&self, t_c: f64, t0_c: f64) -> f64 {
        let d = t_c - t0_c;
        self.higher.iter().rev().fold(0.0, |acc, h| (acc + h) * d) + self.value
    }
}

/// One parameter's polynomial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalParameter {
    /// The parameter's name.
    pub name: String,
    /// Its unit; c_kj is in unit/°C^j.
    pub unit: String,
    /// The polynomial order q_k.
    pub order: usize,
    /// c_k0..c_kq (expansion about [`ThermalModel::t0_c`]).
    pub coefficients: Vec<f64>,
    /// Their standard uncertainties (the covariance's diagonal).
    pub u_coefficients: Vec<f64>,
    /// h_k, present when the fitted points had both heating and cooling legs.
    pub hysteresis: Option<Hysteresis>,
    /// The criterion's score of orders 1, 2, … (lower is better); empty for a fixed order.
    pub order_scores: Vec<f64>,
}

/// The thermal model of a block: [`super::fit_thermal`]'s result, stored with the
/// calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalModel {
    /// Format version, [`THERMAL_MODEL_VERSION`].
    pub version: u32,
    /// The expansion temperature T0, °C.
    pub t0_c: f64,
    /// The fitted points' temperature range [min, max], °C.
    pub range_c: [f64; 2],
    /// Accepted margin beyond the range, °C.
    pub margin_c: f64,
    /// How the orders were chosen.
    pub order_choice: OrderChoice,
    /// The parameters, in the order of the fit's configuration.
    pub parameters: Vec<ThermalParameter>,
    /// Full covariance of all coefficients, rows. Order: parameter by parameter,
    /// c_k0, c_k1, …, c_kq_k, then h_k0, h_k1, … if fitted.
    pub covariance: Vec<Vec<f64>>,
    /// rᵀV⁻¹r at the solution.
    pub chi_squared: f64,
    /// Observations (points × parameters) minus coefficients.
    pub degrees_of_freedom: usize,
    /// √(χ²/ν); reported, never applied to the covariance.
    pub birge_ratio: f64,
    /// χ² above its 99 % quantile: more scatter than the covariances explain.
    pub excess_scatter: bool,
    /// Passes of the errors-in-variables iteration.
    pub passes: usize,
    /// An error common to every point, n×n over the parameters (e.g. the reference
    /// standard's share of every gain and scale factor), if one was given
    /// ([`Self::with_shared_covariance`]). The fit cannot see it — it moves every point
    /// alike, hence only the constant terms c_k0 — so it is not in [`Self::covariance`];
    /// [`Self::evaluate`] adds it, [`Self::residual`] does not (it cancels between a point
    /// and the model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared_covariance: Option<Vec<Vec<f64>>>,
    /// A temperature offset common to every point, standard uncertainty, °C
    /// ([`Self::with_shared_temperature_u`]): e.g. the parameters of every setpoint measured
    /// at a temperature a little off the one read, the same way each time (a block still
    /// drifting the same way during each calibration). Like the shared covariance it is
    /// invisible to the fit; [`Self::evaluate`] adds J·Jᵀ·u² (J = ∂p/∂T there).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shared_u_temperature_c: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The model at one temperature: on the mid curve (hysteresis term 0,
/// [`ThermalModel::evaluate`]) or on a leg ([`ThermalModel::evaluate_on`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalEvaluation {
    /// The temperature, °C.
    pub temperature_c: f64,
    /// p_k(T).
    pub values: Vec<f64>,
    /// Their n×n covariance from the coefficients' covariance.
    pub covariance: Vec<Vec<f64>>,
    /// √ of its diagonal.
    pub u: Vec<f64>,
    /// ∂p_k/∂T, unit/°C.
    pub slope_per_c: Vec<f64>,
    /// Its standard uncertainty.
    pub u_slope_per_c: Vec<f64>,
}

/// A point compared with the model: r = values − p(T) on the point's leg.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOutResidual {
    /// The point's index in the list given.
    pub point_index: usize,
    /// Its temperature, °C.
    pub temperature_c: f64,
    /// Its leg.
    pub leg: Leg,
    /// r_k.
    pub residuals: Vec<f64>,
    /// V = Σ_point + G·C·Gᵀ + J·Jᵀ·u_T², rows.
    pub covariance: Vec<Vec<f64>>,
    /// z_k = r_k/√V_kk.
    pub z: Vec<f64>,
    /// rᵀV⁻¹r (χ² with n degrees of freedom if model and point are right).
    pub chi_squared: f64,
}

pub(super) fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| (0..m.ncols()).map(|c| m[(r, c)]).collect())
        .collect()
}

impl ThermalModel {
    /// The columns' offsets, after checking that a (possibly deserialized) model is
    /// consistent.
    pub(super) fn layout(&self) -> Result<(Vec<usize>, usize, DMatrix<f64>)> {
        let (offsets, p) = self.offsets()?;
        let c = DMatrix::from_fn(p, p, |r, k| self.covariance[r][k]);
        if !c.iter().all(|x| x.is_finite()) || !(self.t0_c.is_finite()) {
            return Err(ProcedureError::InvalidArgument {
                field: "thermal model",
                reason: "non-finite coefficient covariance or t0_c",
            });
        }
        Ok((offsets, p, c))
    }

    /// The columns' offsets and their number, after the structural checks of
    /// [`Self::layout`] (not the covariance's values).
    fn offsets(&self) -> Result<(Vec<usize>, usize)> {
        let bad = |reason| {
            Err(ProcedureError::InvalidArgument {
                field: "thermal model",
                reason,
            })
        };
        if !(1..=THERMAL_MODEL_VERSION).contains(&self.version) {
            return bad("unsupported version (expected 1 or 2)");
        }
        let mut offsets = Vec::with_capacity(self.parameters.len());
        let mut p = 0;
        for par in &self.parameters {
            if !(1..=super::MAX_ORDER).contains(&par.order) {
                return bad("a parameter's order is not 1..=3");
            }
            if par.coefficients.len() != par.order + 1 {
                return bad("a parameter's coefficient count is not its order + 1");
            }
            if let Some(h) = &par.hysteresis
                && (h.higher.len() != h.u_higher.len() || (self.version < 2 && h.terms() > 1))
            {
                return bad("a hysteresis' higher terms do not match their u or the version");
            }
            offsets.push(p);
            p += par.order + 1 + par.hysteresis.as_ref().map_or(0, Hysteresis::terms);
        }
        if self.covariance.len() != p || self.covariance.iter().any(|r| r.len() != p) {
            return bad("the covariance is not square over all coefficients");
        }
        Ok((offsets, p))
    }

    /// Values, gradient rows (n×p) over the coefficients for hysteresis sign s, and slopes.
    pub(super) fn at(
        &self,
        t_c: f64,
        s: f64,
        offsets: &[usize],
        p: usize,
    ) -> (DVector<f64>, DMatrix<f64>, DVector<f64>, DMatrix<f64>) {
        let n = self.parameters.len();
        let d = t_c - self.t0_c;
        let mut g = DMatrix::zeros(n, p);
        let mut gs = DMatrix::zeros(n, p);
        let mut values = DVector::zeros(n);
        let mut slopes = DVector::zeros(n);
        for (k, par) in self.parameters.iter().enumerate() {
            let c = DVector::from_column_slice(&par.coefficients);
            let h_terms = par.hysteresis.as_ref().map_or(0, Hysteresis::terms);
            let row = scalar::row(d, par.order, h_terms, s);
            for (j, v) in row.iter().enumerate() {
                g[(k, offsets[k] + j)] = *v;
            }
            // ∂/∂c_kj of dp/dT = j·d^(j−1).
            for j in 1..=par.order {
                gs[(k, offsets[k] + j)] = j as f64 * d.powi(j as i32 - 1);
            }
            values[k] = row.rows(0, par.order + 1).dot(&c)
                + par
                    .hysteresis
                    .as_ref()
                    .map_or(0.0, |h| s * h.at(t_c, self.t0_c));
            slopes[k] = scalar::slope(&c, par.order, d);
        }
        (values, g, slopes, gs)
    }

    /// The model with `shared` (n×n, symmetric, finite, positive semi-definite diagonal),
    /// an error common to every point, added to what [`Self::evaluate`] reports (see
    /// [`Self::shared_covariance`]); replaces one given before.
    pub fn with_shared_covariance(mut self, shared: Vec<Vec<f64>>) -> Result<Self> {
        self.shared_matrix(&shared)?;
        self.shared_covariance = Some(shared);
        Ok(self)
    }

    /// The model with `u_c` (°C, finite, ≥ 0), a temperature offset common to every point,
    /// in what [`Self::evaluate`] reports (see [`Self::shared_u_temperature_c`]).
    pub fn with_shared_temperature_u(mut self, u_c: f64) -> Result<Self> {
        if !(u_c.is_finite() && u_c >= 0.0) {
            return Err(ProcedureError::InvalidArgument {
                field: "thermal model shared temperature uncertainty",
                reason: "not finite and ≥ 0",
            });
        }
        self.shared_u_temperature_c = u_c;
        Ok(self)
    }

    fn shared_matrix(&self, shared: &[Vec<f64>]) -> Result<DMatrix<f64>> {
        let n = self.parameters.len();
        let bad = |reason| ProcedureError::InvalidArgument {
            field: "thermal model shared covariance",
            reason,
        };
        if shared.len() != n || shared.iter().any(|r| r.len() != n) {
            return Err(bad("not n×n over the parameters"));
        }
        let m = DMatrix::from_fn(n, n, |i, j| shared[i][j]);
        let symmetric = (0..n).all(|i| {
            (0..n).all(|j| {
                (m[(i, j)] - m[(j, i)]).abs()
                    <= 1e-12 * (m[(i, i)] * m[(j, j)]).sqrt().max(f64::MIN_POSITIVE)
            })
        });
        if !m.iter().all(|x| x.is_finite()) || !symmetric || (0..n).any(|i| m[(i, i)] < 0.0) {
            return Err(bad("not finite, symmetric, with a non-negative diagonal"));
        }
        Ok(m)
    }

    /// The usable range [min − margin, max + margin], °C.
    pub fn usable_range_c(&self) -> [f64; 2] {
        [
            self.range_c[0] - self.margin_c,
            self.range_c[1] + self.margin_c,
        ]
    }

    /// Whether `t_c` is inside [`Self::usable_range_c`].
    pub fn covers(&self, t_c: f64) -> bool {
        self.check_temperature(t_c).is_ok()
    }

    pub(super) fn check_temperature(&self, t_c: f64) -> Result<()> {
        let [lo, hi] = self.usable_range_c();
        if t_c.is_finite() && t_c >= lo && t_c <= hi {
            Ok(())
        } else {
            Err(ProcedureError::OutsideCalibratedRange {
                quantity: "temperature",
                value: t_c,
                min: lo,
                max: hi,
                unit: "°C",
            })
        }
    }

    /// Every parameter at `t_c` on the mid curve (hysteresis term 0), with the full n×n
    /// covariance G·C·Gᵀ and the slopes ∂p/∂T. Refuses temperatures outside
    /// [`Self::usable_range_c`] (module docs: range policy) and NaN.
    pub fn evaluate(&self, t_c: f64) -> Result<ThermalEvaluation> {
        self.evaluate_on(t_c, Leg::Soak)
    }

    /// Every parameter at `t_c` on `leg`: the mid curve plus s·h_k(T) (s = ±½ heating and
    /// cooling, 0 soaked), its covariance with the hysteresis coefficients' share; otherwise
    /// as [`Self::evaluate`].
    pub fn evaluate_on(&self, t_c: f64, leg: Leg) -> Result<ThermalEvaluation> {
        let (offsets, p, c) = self.layout()?;
        self.check_temperature(t_c)?;
        let (values, g, slopes, gs) = self.at(t_c, leg.sign(), &offsets, p);
        let mut cov = &g * &c * g.transpose();
        if let Some(shared) = &self.shared_covariance {
            cov += self.shared_matrix(shared)?;
        }
        cov += &slopes * slopes.transpose() * self.shared_u_temperature_c.powi(2);
        let cov_slope = &gs * &c * gs.transpose();
        Ok(ThermalEvaluation {
            temperature_c: t_c,
            values: values.iter().copied().collect(),
            u: cov.diagonal().iter().map(|v| v.max(0.0).sqrt()).collect(),
            covariance: rows(&cov),
            slope_per_c: slopes.iter().copied().collect(),
            u_slope_per_c: cov_slope
                .diagonal()
                .iter()
                .map(|v| v.max(0.0).sqrt())
                .collect(),
        })
    }

    /// The parameter values at `t_c` on `leg`, without the range check and without a
    /// covariance: for the corrections of [`super::window`] (W1), which look at most a
    /// window's span beyond the fitted indexes. Not for compensation ([`Self::evaluate`]).
    /// Errors: an inconsistent model, a non-finite `t_c`.
    pub fn values_on(&self, t_c: f64, leg: Leg) -> Result<Vec<f64>> {
        self.offsets()?;
        if !(t_c.is_finite() && self.t0_c.is_finite()) {
            return Err(ProcedureError::InvalidArgument {
                field: "temperature",
                reason: "not finite",
            });
        }
        let d = t_c - self.t0_c;
        Ok(self
            .parameters
            .iter()
            .map(|par| {
                let mid = par
                    .coefficients
                    .iter()
                    .rev()
                    .fold(0.0, |acc, c| acc * d + c);
                mid + par
                    .hysteresis
                    .as_ref()
                    .map_or(0.0, |h| leg.sign() * h.at(t_c, self.t0_c))
            })
            .collect())
    }

    /// The compensated residual of one point: r = values − p(T, s(leg)), with
    /// V = Σ_point + G·C·Gᵀ + J·Jᵀ·u_T² (J = ∂p/∂T at T), z_k = r_k/√V_kk and χ² = rᵀV⁻¹r.
    /// `point_index` is reported as given. The point must be in the usable range.
    pub fn residual(&self, point: &ThermalPoint, point_index: usize) -> Result<HeldOutResidual> {
        self.residual_with(point, point_index, None)
    }

    /// [`Self::residual`] of a point whose values were corrected by δ(c), a function of the
    /// model's own coefficients with Jacobian `d` = ∂δ/∂c (n×p): the model's share is then
    /// (G + D)·C·(G + D)ᵀ ([`super::corrected`]).
    pub(super) fn residual_with(
        &self,
        point: &ThermalPoint,
        point_index: usize,
        d: Option<&DMatrix<f64>>,
    ) -> Result<HeldOutResidual> {
        let (offsets, p, c) = self.layout()?;
        let n = self.parameters.len();
        let sigma = check_point(point, n, point_index)?;
        self.check_temperature(point.temperature_c)?;
        let (pred, mut g, slopes, _) = self.at(point.temperature_c, point.leg.sign(), &offsets, p);
        if let Some(d) = d {
            g += d;
        }
        let r = DVector::from_column_slice(&point.values) - pred;
        let v = sigma
            + &g * &c * g.transpose()
            + &slopes * slopes.transpose() * point.u_temperature_c.powi(2);
        let chol =
            nalgebra::Cholesky::new(v.clone()).ok_or_else(|| ProcedureError::InvalidEntry {
                what: "thermal point",
                index: point_index,
                quantity: "residual covariance",
                reason: "not positive definite".into(),
            })?;
        let chi_squared = r.dot(&chol.solve(&r));
        Ok(HeldOutResidual {
            point_index,
            temperature_c: point.temperature_c,
            leg: point.leg,
            z: (0..n).map(|k| r[k] / v[(k, k)].sqrt()).collect(),
            residuals: r.iter().copied().collect(),
            covariance: rows(&v),
            chi_squared,
        })
    }
}

/// [`ThermalModel::residual`] of every held-out point of `points` (indexed in `points`)
/// inside the model's usable range; one beyond it cannot be verified (the model refuses to
/// extrapolate: module docs, range policy) and has no residual — e.g. a ramp's held-out
/// window at a turn that went further than any fitted window.
pub fn verify_held_out(
    model: &ThermalModel,
    points: &[ThermalPoint],
) -> Result<Vec<HeldOutResidual>> {
    points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.held_out && model.covers(p.temperature_c))
        .map(|(i, p)| model.residual(p, i))
        .collect()
}
