//! The block's temperature sensor calibrated against the chamber's reference probe:
//! T = a0 + a1·(v − v0) (+ a2·(v − v0)²) with errors in both variables, and the conversion of
//! a reading to °C with its uncertainty.
//!
//! Fit (P1): weighted least squares with the effective variance
//! u_eff,i² = u_T,i² + (dT/dv)²·u_v,i² (slope from the previous pass, iterated to
//! convergence), v0 = the mean reading (so a0 and a1 are nearly uncorrelated).
//! Conversion (P2): T(v) with u_T² = g·C·gᵀ + (dT/dv)²·u_v², g = (1, v − v0, (v − v0)²).
//! The order is fixed 1 by default (a platinum or silicon sensor is linear to well below
//! the chamber's uniformity over −40…+60 °C); [`OrderChoice::Select`] chooses 1 or 2 by the
//! same criteria as the thermal fit, the distinct temperatures being the reference
//! readings'. Readings outside the calibrated range (± `margin_v`) are refused.

use super::scalar::{self, ScalarFit, ScalarObs};
use super::{OrderChoice, SAME_TEMPERATURE_C, distinct_groups};
use crate::error::{ProcedureError, Result};
use crate::stats::chi_squared_quantile;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The serialized form's version ([`ProbeModel::version`]).
pub const PROBE_MODEL_VERSION: u32 = 1;

/// One comparison: the block's sensor reading and the reference probe at the same time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbePoint {
    /// The block's temperature-sensor reading, V.
    pub reading_v: f64,
    /// Its standard uncertainty, V (≥ 0).
    pub u_reading_v: f64,
    /// The reference probe, °C.
    pub reference_c: f64,
    /// Its standard uncertainty (probe certificate, chamber gradient), °C (> 0).
    pub u_reference_c: f64,
}

/// How to fit the probe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeFitConfig {
    /// Fixed(1) (default), Fixed(2), or Select with max_order ≤ 2.
    pub order: OrderChoice,
    /// [`ProbeModel::to_celsius`] accepts readings this far beyond the calibrated range, V.
    pub margin_v: f64,
}

impl Default for ProbeFitConfig {
    fn default() -> Self {
        ProbeFitConfig {
            order: OrderChoice::Fixed(1),
            margin_v: 0.0,
        }
    }
}

/// The fitted temperature sensor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeModel {
    /// Format version, [`PROBE_MODEL_VERSION`].
    pub version: u32,
    /// Expansion point v0 (the mean reading), V.
    pub v0_v: f64,
    /// Order (1 or 2).
    pub order: usize,
    /// a0 (°C), a1 (°C/V), a2 (°C/V²).
    pub coefficients: Vec<f64>,
    /// Their full covariance, rows.
    pub covariance: Vec<Vec<f64>>,
    /// Calibrated readings [min, max], V.
    pub range_v: [f64; 2],
    /// Accepted margin beyond it, V.
    pub margin_v: f64,
    /// χ² with the effective variances.
    pub chi_squared: f64,
    /// Points minus coefficients.
    pub degrees_of_freedom: usize,
    /// √(χ²/ν), reported, not applied.
    pub birge_ratio: f64,
    /// χ² above its 99 % quantile.
    pub excess_scatter: bool,
    /// The criterion's scores of orders 1, 2 (empty for a fixed order).
    pub order_scores: Vec<f64>,
}

/// Fits (P1). Errors name the point index and quantity, or the missing temperatures.
pub fn fit_probe(points: &[ProbePoint], config: &ProbeFitConfig) -> Result<ProbeModel> {
    let max_order = match config.order {
        OrderChoice::Fixed(q) => q,
        OrderChoice::Select { max_order, .. } => max_order,
    };
    if !(1..=2).contains(&max_order) {
        return Err(ProcedureError::InvalidArgument {
            field: "order",
            reason: "the probe polynomial's order is 1 or 2",
        });
    }
    if !(config.margin_v.is_finite() && config.margin_v >= 0.0) {
        return Err(ProcedureError::InvalidArgument {
            field: "margin_v",
            reason: "must be finite and ≥ 0",
        });
    }
    for (i, p) in points.iter().enumerate() {
        let bad = |quantity, reason: &str| ProcedureError::InvalidEntry {
            what: "probe point",
            index: i,
            quantity,
            reason: reason.into(),
        };
        if !p.reading_v.is_finite() {
            return Err(bad("reading_v", "not finite"));
        }
        if !(p.u_reading_v.is_finite() && p.u_reading_v >= 0.0) {
            return Err(bad("u_reading_v", "must be finite and ≥ 0"));
        }
        if !p.reference_c.is_finite() {
            return Err(bad("reference_c", "not finite"));
        }
        if !(p.u_reference_c.is_finite() && p.u_reference_c > 0.0) {
            return Err(bad("u_reference_c", "must be finite and > 0"));
        }
    }
    if points.is_empty() {
        return Err(ProcedureError::Empty {
            what: "probe points",
        });
    }
    let refs: Vec<f64> = points.iter().map(|p| p.reference_c).collect();
    let (groups, n_groups) = distinct_groups(&refs, SAME_TEMPERATURE_C);
    if n_groups < max_order + 2 {
        return Err(ProcedureError::TooFewTemperatures {
            what: "probe fit".into(),
            got: n_groups,
            need: max_order + 2,
            order: max_order,
        });
    }
    let v0 = points.iter().map(|p| p.reading_v).sum::<f64>() / points.len() as f64;
    // The abscissa is the reading (with u_v), the ordinate the reference (with u_T).
    let obs: Vec<ScalarObs> = points
        .iter()
        .map(|p| ScalarObs {
            x: p.reading_v,
            u_x: p.u_reading_v,
            y: p.reference_c,
            var_y: p.u_reference_c.powi(2),
            s: 0.0,
        })
        .collect();
    let (order, order_scores) = match config.order {
        OrderChoice::Fixed(q) => (q, Vec::new()),
        OrderChoice::Select {
            max_order,
            criterion,
        } => scalar::select_order(
            "probe order selection",
            &obs,
            &groups,
            n_groups,
            v0,
            max_order,
            false,
            criterion,
        )?,
    };
    let fit: ScalarFit = scalar::fit_scalar("probe fit", &obs, v0, order, false)?;
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.reading_v), b.max(p.reading_v))
        });
    let p = order + 1;
    Ok(ProbeModel {
        version: PROBE_MODEL_VERSION,
        v0_v: v0,
        order,
        coefficients: fit.coef.iter().copied().collect(),
        covariance: (0..p)
            .map(|r| (0..p).map(|c| fit.cov[(r, c)]).collect())
            .collect(),
        range_v: [lo, hi],
        margin_v: config.margin_v,
        chi_squared: fit.chi_squared,
        degrees_of_freedom: fit.dof,
        birge_ratio: (fit.chi_squared / fit.dof as f64).sqrt(),
        excess_scatter: fit.chi_squared > chi_squared_quantile(0.99, fit.dof as f64),
        order_scores,
    })
}

/// (P3) A one-point calibration: the sensor compared with the probe at a single soak.
/// T = a0 + a1·(v − v0) with v0 = the reading, a0 = the reference (u² = u_T² + a1²·u_v²)
/// and a1 the nominal slope `slope_c_per_v` with relative standard uncertainty
/// `slope_u_rel` (the sensor's tolerance): a converted temperature's u grows with its
/// distance from the soak, |T − a0|·slope_u_rel. Not a fit: χ² = 0 on 0 degrees of freedom.
pub fn one_point_probe(
    point: &ProbePoint,
    slope_c_per_v: f64,
    slope_u_rel: f64,
    margin_v: f64,
) -> Result<ProbeModel> {
    let bad = |field, reason| Err(ProcedureError::InvalidArgument { field, reason });
    if !(slope_c_per_v.is_finite() && slope_c_per_v != 0.0) {
        return bad("slope_c_per_v", "must be finite and non-zero");
    }
    if !(slope_u_rel.is_finite() && slope_u_rel >= 0.0) {
        return bad("slope_u_rel", "must be finite and ≥ 0");
    }
    if !(margin_v.is_finite() && margin_v >= 0.0) {
        return bad("margin_v", "must be finite and ≥ 0");
    }
    if !(point.reading_v.is_finite()
        && point.u_reading_v.is_finite()
        && point.u_reading_v >= 0.0
        && point.reference_c.is_finite()
        && point.u_reference_c.is_finite()
        && point.u_reference_c > 0.0)
    {
        return Err(ProcedureError::InvalidEntry {
            what: "probe point",
            index: 0,
            quantity: "reading_v/reference_c",
            reason: "not finite, or a negative (reference: non-positive) uncertainty".into(),
        });
    }
    let u_slope = slope_u_rel * slope_c_per_v.abs();
    let var_a0 = point.u_reference_c.powi(2) + (slope_c_per_v * point.u_reading_v).powi(2);
    Ok(ProbeModel {
        version: PROBE_MODEL_VERSION,
        v0_v: point.reading_v,
        order: 1,
        coefficients: vec![point.reference_c, slope_c_per_v],
        covariance: vec![vec![var_a0, 0.0], vec![0.0, u_slope * u_slope]],
        range_v: [point.reading_v, point.reading_v],
        margin_v,
        chi_squared: 0.0,
        degrees_of_freedom: 0,
        // No scatter to judge (stored as JSON: a number, not NaN).
        birge_ratio: 0.0,
        excess_scatter: false,
        order_scores: Vec::new(),
    })
}

impl ProbeModel {
    /// (P2): the temperature of reading `v` (standard uncertainty `u_v`) and its standard
    /// uncertainty, both °C. Refuses readings outside the calibrated range ± margin.
    pub fn to_celsius(&self, v: f64, u_v: f64) -> Result<(f64, f64)> {
        let p = self.order.min(2) + 1;
        if self.version != PROBE_MODEL_VERSION
            || !(1..=2).contains(&self.order)
            || self.coefficients.len() != p
            || self.covariance.len() != p
            || self.covariance.iter().any(|r| r.len() != p)
        {
            return Err(ProcedureError::InvalidArgument {
                field: "probe model",
                reason: "unsupported version or inconsistent coefficient/covariance sizes",
            });
        }
        if !(u_v.is_finite() && u_v >= 0.0) {
            return Err(ProcedureError::InvalidArgument {
                field: "u_v",
                reason: "must be finite and ≥ 0",
            });
        }
        let (lo, hi) = (
            self.range_v[0] - self.margin_v,
            self.range_v[1] + self.margin_v,
        );
        if !(v.is_finite() && v >= lo && v <= hi) {
            return Err(ProcedureError::OutsideCalibratedRange {
                quantity: "probe reading",
                value: v,
                min: lo,
                max: hi,
                unit: "V",
            });
        }
        let fit = ScalarFit {
            coef: DVector::from_column_slice(&self.coefficients),
            cov: DMatrix::from_fn(p, p, |r, c| self.covariance[r][c]),
            chi_squared: self.chi_squared,
            dof: self.degrees_of_freedom,
            order: self.order,
            x0: self.v0_v,
        };
        let (t, var, slope) = fit.predict(v, 0.0);
        Ok((t, (var + slope * slope * u_v * u_v).sqrt()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_one_point_calibration_is_exact_at_its_soak_and_widens_with_distance() {
        let p = ProbePoint {
            reading_v: 0.262,
            u_reading_v: 1e-5,
            reference_c: 25.1,
            u_reference_c: 0.05,
        };
        let m = one_point_probe(&p, 100.0, 0.01, 1.0).unwrap();
        let (t, u) = m.to_celsius(0.262, 0.0).unwrap();
        assert!((t - 25.1).abs() < 1e-12);
        assert!((u - (0.05f64.powi(2) + 1e-6).sqrt()).abs() < 1e-12, "{u}");
        // 40 °C away (0.4 V): the slope's 1 % adds 0.4 °C.
        let (t, u) = m.to_celsius(0.662, 0.0).unwrap();
        assert!((t - 65.1).abs() < 1e-9, "{t}");
        assert!(
            (u - (0.05f64.powi(2) + 1e-6 + 0.16).sqrt()).abs() < 1e-9,
            "{u}"
        );
        // Outside the margin: refused.
        assert!(m.to_celsius(1.3, 0.0).is_err());
        assert!(one_point_probe(&p, 0.0, 0.01, 1.0).is_err());
        let nan = ProbePoint {
            reference_c: f64::NAN,
            ..p
        };
        assert!(one_point_probe(&nan, 100.0, 0.01, 1.0).is_err());
    }
    use rand::prelude::*;
    use rand_distr::StandardNormal;

    /// A linear sensor of 10 mV/°C about 2.5 V at 25 °C, read at 9
    /// temperatures −40…+60 °C; the converted temperature of fresh readings must cover the
    /// truth as stated.
    #[test]
    fn to_celsius_covers_the_truth_over_seeds() {
        let volts = |t: f64| 2.5 + 0.01 * (t - 25.0);
        let (u_v, u_ref) = (2e-4, 0.03);
        let temps: Vec<f64> = (0..9).map(|i| -40.0 + 12.5 * i as f64).collect();
        let seeds = 400;
        let (mut z2, mut inside, mut count) = (0.0, 0, 0);
        for seed in 0..seeds {
            let mut rng = StdRng::seed_from_u64(1000 + seed);
            let mut g = || -> f64 { rng.sample(StandardNormal) };
            let points: Vec<ProbePoint> = temps
                .iter()
                .map(|&t| ProbePoint {
                    reading_v: volts(t) + u_v * g(),
                    u_reading_v: u_v,
                    reference_c: t + u_ref * g(),
                    u_reference_c: u_ref,
                })
                .collect();
            let model = fit_probe(&points, &ProbeFitConfig::default()).unwrap();
            for t in [-30.0, 5.0, 42.0] {
                let (est, u) = model.to_celsius(volts(t) + u_v * g(), u_v).unwrap();
                let z = (est - t) / u;
                z2 += z * z;
                inside += usize::from(z.abs() < 1.96);
                count += 1;
            }
        }
        let mean_z2 = z2 / count as f64;
        let coverage = inside as f64 / count as f64;
        eprintln!("probe: mean z² {mean_z2:.3}, 95 % coverage {coverage:.3} over {count}");
        assert!((0.85..1.15).contains(&mean_z2), "mean z² {mean_z2}");
        assert!((0.93..0.97).contains(&coverage), "coverage {coverage}");
    }

    #[test]
    fn bad_probe_input_is_named_and_out_of_range_refused() {
        let good = |t: f64| ProbePoint {
            reading_v: 2.5 + 0.01 * t,
            u_reading_v: 1e-4,
            reference_c: t,
            u_reference_c: 0.05,
        };
        let mut pts: Vec<_> = [-40.0, 0.0, 20.0, 60.0].map(good).to_vec();
        pts[2].reading_v = f64::NAN;
        let e = fit_probe(&pts, &ProbeFitConfig::default()).unwrap_err();
        assert!(e.to_string().contains("probe point #2") && e.to_string().contains("reading_v"));
        let two: Vec<_> = [-40.0, 60.0].map(good).to_vec();
        let e = fit_probe(&two, &ProbeFitConfig::default()).unwrap_err();
        assert!(matches!(
            e,
            ProcedureError::TooFewTemperatures {
                got: 2,
                need: 3,
                ..
            }
        ));
        let pts: Vec<_> = [-40.0, 0.0, 20.0, 60.0].map(good).to_vec();
        let m = fit_probe(&pts, &ProbeFitConfig::default()).unwrap();
        assert!((m.to_celsius(2.7, 0.0).unwrap().0 - 20.0).abs() < 1e-6);
        let e = m.to_celsius(3.2, 0.0).unwrap_err();
        assert!(
            matches!(e, ProcedureError::OutsideCalibratedRange { .. }),
            "{e}"
        );
        let json = serde_json::to_string(&m).unwrap();
        let back: ProbeModel = serde_json::from_str(&json).unwrap();
        let (t0, u0) = m.to_celsius(2.61, 1e-4).unwrap();
        let (t1, u1) = back.to_celsius(2.61, 1e-4).unwrap();
        assert!((t0 - t1).abs() < 1e-12 && (u0 - u1).abs() < 1e-12);
        assert!(json.contains("\"version\":1"));
    }
}
