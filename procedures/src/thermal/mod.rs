//! Thermal calibration: every sensor-level parameter as a function of temperature, with
//! honest uncertainty; the block's temperature sensor against the chamber's reference probe;
//! and the soak detector that says when a setpoint is reached.
//!
//! # The model ([`fit_thermal`])
//!
//! The station calibrates the block at several temperatures (soak method: one
//! accelerometer / gyro / channel estimate with full covariance per setpoint) or along
//! heating and cooling ramps. Each gives a [`ThermalPoint`]: the n parameter values at the
//! indexing temperature T_i (standard uncertainty u_T,i) with their full n×n covariance Σ_i.
//! Per parameter k the model is
//!
//! ```text
//!     p_k(T) = Σ_{j=0..q_k} c_kj·(T − T0)^j + s(leg)·h_k(T),   s = +½ heating, −½ cooling, 0 soak
//!     h_k(T) = Σ_{j=0..q_k−1} h_kj·(T − T0)^j    (a constant for q_k = 1)                      (T1)
//! ```
//!
//! h_k(T) is the hysteresis (heating minus cooling); it is in the model only when the fitted
//! points contain both a heating and a cooling leg, so it is measured and reported, never
//! hidden in the polynomial. Its order is that of the polynomial's slope: a block whose
//! parameters follow its temperature with a play (lagging by h_T heating, leading by h_T
//! cooling) reads p(T ∓ h_T) ≈ p(T) ∓ h_T·p'(T), a hysteresis −2h_T·p'(T) of order q_k − 1
//! that a constant misses by up to 2h_T·|Δp'| over the range (with the A-30's quadratic bias
//! term 0.5 µg/°C² and 0.05 °C of play, 0.01 mg over −40…+60 °C: ten times a ramp window's u). All parameters are fitted at once by generalized least squares
//! with the block-diagonal observation covariance
//!
//! ```text
//!     V_i = Σ_i + J_i·J_iᵀ·u_T,i²,   J_i = ∂p/∂T at T_i                                       (T2)
//! ```
//!
//! (errors in variables to first order; J from the previous pass, starting from J = 0,
//! iterated until the coefficients move by less than 10⁻⁶ of their uncertainty):
//! ĉ = (XᵀV⁻¹X)⁻¹XᵀV⁻¹y, C = (XᵀV⁻¹X)⁻¹ (T3). [`ThermalModel`] documents the order of the
//! coefficients in C.
//!
//! # The order criterion
//!
//! Orders are 1..=3 per parameter, fixed or selected from that parameter's own data (its
//! values and variances, the cross-parameter correlations ignored) by [`Criterion`]:
//!
//! * [`Criterion::Bic`] (the default): BIC = χ²_min + k·ln N, k the number of coefficients
//!   (with the h_kj), N the number of distinct temperatures (points within
//!   [`SAME_TEMPERATURE_C`] of each other are one temperature). It uses the stated
//!   covariances, which the soak fits deliver, is deterministic and cheap, and is consistent
//!   (picks the true order as the data grow).
//! * [`Criterion::LeaveOneTemperatureOut`]: Σ z² of each temperature's points predicted by
//!   a fit without that temperature; the lowest order within √(2N) (N points) of the best
//!   score is taken (the one-standard-error rule: an over-fitted but unbiased model still
//!   predicts with z ~ N(0, 1), so the plain minimum hardly penalises too high an order).
//!   It checks the model where it was not fitted, but with the usual 5–9 temperatures it is
//!   noisier than BIC (leaving out an end temperature is an extrapolation) and costs one fit
//!   per temperature and order.
//!
//! A polynomial of order q needs q + 2 distinct temperatures (q + 1 to determine it, one to
//! check it); with [`OrderChoice::Select`] the largest order must be determined.
//!
//! # Scatter policy
//!
//! The covariance is never scaled by the Birge ratio R_B = √(χ²/ν): the per-point
//! covariances come from fits that already reported their own uncertainty, and a silent
//! inflation would hide a model that is wrong (too low an order, an unmodelled hysteresis).
//! Instead [`ThermalModel::excess_scatter`] is set when χ² exceeds its 99 % quantile for ν
//! degrees of freedom; the station shows it and the operator decides (more temperatures, a
//! higher order, or accepting an inflated uncertainty explicitly).
//!
//! # The range policy
//!
//! [`ThermalModel::evaluate`] refuses temperatures outside the fitted points' range widened
//! by [`ThermalFitConfig::margin_c`] (default 0): a polynomial's extrapolation has no
//! support in the data, and its covariance does not know that. Held-out points are not part
//! of the range.
//!
//! # Hysteresis
//!
//! [`ThermalModel::evaluate`] gives the mid curve (s = 0): the compensation applied in
//! operation, where the block does not know whether it is heating or cooling; |h|/2 is the
//! error left by that, reported per parameter with its uncertainty (h_k0, at T0).
//! [`ThermalModel::evaluate_on`] gives a leg's curve with its uncertainty, and
//! [`ThermalModel::residual`] compares a point with the model on the point's own leg.
//!
//! # Limits
//!
//! First-order errors in variables (the temperature error enters through the local slope;
//! the curvature's contribution, ½·p''·u_T², is neglected). Points of different temperatures
//! are taken as independent (no common chamber error). The hysteresis is a polynomial in T
//! per parameter, not a function of the ramp rate; close after a reversal of the
//! temperature (within 2h_T of it) a play has not yet switched sides, which (T1) ignores.
//!
//! | file | what |
//! |---|---|
//! | [`poly`] | the inputs, the order selection and the joint fit (T1–T3) |
//! | [`model`] | [`ThermalModel`]: evaluation, compensated residuals, held-out verification |
//! | [`probe`] | the block's temperature sensor against the reference probe |
//! | [`soak`] | streaming soak detection from the temperature and bias trends |
//! | [`window`] | a ramp window's estimates against the parameters' change through it (W1) |

pub mod corrected;
pub mod model;
pub mod poly;
pub mod probe;
mod scalar;
pub mod soak;
pub mod window;

#[cfg(test)]
mod poly_tests;

pub use corrected::{fit_thermal_forward, verify_held_out_corrected};
pub use model::{HeldOutResidual, Hysteresis, ThermalEvaluation, ThermalModel, ThermalParameter};
pub use model::{THERMAL_MODEL_VERSION, verify_held_out};
pub use poly::{
    Criterion, Leg, OrderChoice, ParameterName, ThermalFitConfig, ThermalPoint, fit_thermal,
};
pub use probe::{
    PROBE_MODEL_VERSION, ProbeFitConfig, ProbeModel, ProbePoint, fit_probe, one_point_probe,
};
pub use soak::{SoakConfig, SoakDetector, SoakStatus, SoakTrends, Trend};
pub use window::{accel_window_bias, gyro_window_bias};

use crate::error::{ProcedureError, Result};
use nalgebra::DMatrix;

/// Temperatures closer than this to the lowest of a group count as one distinct temperature
/// (for the order criterion and the q + 2 rule), in °C.
pub const SAME_TEMPERATURE_C: f64 = 0.5;

/// Largest polynomial order accepted.
pub const MAX_ORDER: usize = 3;

/// Groups values (temperatures) into distinct ones: a new group starts when a value is more
/// than `tolerance` above the lowest of the current group. Returns the group of each value
/// and the number of groups.
pub(crate) fn distinct_groups(values: &[f64], tolerance: f64) -> (Vec<usize>, usize) {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut group = vec![0; values.len()];
    let mut count = 0;
    let mut lowest = f64::NEG_INFINITY;
    for &i in &order {
        if count == 0 || values[i] - lowest > tolerance {
            count += 1;
            lowest = values[i];
        }
        group[i] = count - 1;
    }
    (group, count)
}

/// Checks a covariance given as rows: n×n, finite, symmetric (to 10⁻⁹ of the diagonal's
/// scale) and positive definite. Errors name the entry `what` #`index`.
pub(crate) fn check_covariance(
    rows: &[Vec<f64>],
    n: usize,
    what: &'static str,
    index: usize,
) -> Result<DMatrix<f64>> {
    let bad = |reason: String| ProcedureError::InvalidEntry {
        what,
        index,
        quantity: "covariance",
        reason,
    };
    if rows.len() != n {
        return Err(bad(format!("{} rows, expected {n} (n×n)", rows.len())));
    }
    if let Some((r, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != n) {
        return Err(bad(format!(
            "row {r} has {} entries, expected {n} (must be square)",
            row.len()
        )));
    }
    let m = DMatrix::from_fn(n, n, |r, c| rows[r][c]);
    for r in 0..n {
        for c in 0..n {
            if !m[(r, c)].is_finite() {
                return Err(bad(format!("non-finite element ({r}, {c})")));
            }
            let scale = (m[(r, r)].abs() * m[(c, c)].abs()).sqrt();
            if (m[(r, c)] - m[(c, r)]).abs() > 1e-9 * scale {
                return Err(bad(format!("not symmetric at ({r}, {c})")));
            }
        }
    }
    if nalgebra::Cholesky::new(m.clone()).is_none() {
        return Err(bad("not positive definite".into()));
    }
    Ok(m)
}

/// Maps the sensor fits' least-squares failure onto this crate's error.
pub(crate) fn from_lsq(what: &'static str, e: crate::sensor::SensorError) -> ProcedureError {
    ProcedureError::Degenerate {
        what,
        reason: e.to_string(),
    }
}
