//! Datasheet limits per block model, and the conformity records of the sensor estimates.
//!
//! Every estimated parameter becomes a [`Measurement`] in the datasheet's unit (mg, ppm,
//! mrad, °/h, °/h/g, %) with its standard uncertainty and a guard-banded verdict from
//! [`decide`] (ILAC-G8). The defaults are the thesis's sensors (method notes §1): A-30
//! accelerometers and DNG-15 gyros.
//!
//! Unit conversions: g₀ = 9.80665 m/s² ([`STANDARD_GRAVITY_M_PER_S2`](super::STANDARD_GRAVITY_M_PER_S2)) for "g";
//! misalignments as small angles, Sᵢⱼ ≈ angle in rad.

use serde::{Deserialize, Serialize};

use super::STANDARD_GRAVITY_M_PER_S2 as G0;
use super::{AXIS_NAMES, AccelEstimate, GSensitivityModel, GyroEstimate};
use crate::verdict::{Limits, Measurement, decide};

/// rad/s → °/h: multiply a rate in rad/s by this.
pub const DEG_PER_H_PER_RAD_PER_S: f64 = 180.0 / std::f64::consts::PI * 3600.0;

/// m/s² → mg (g = standard gravity): multiply a specific force in m/s² by this.
pub const MG_PER_M_PER_S2: f64 = 1e3 / G0;

/// Accelerometer limits, symmetric ± half-widths in datasheet units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AccelLimits {
    /// Bias, ± mg (A-30: 10).
    pub bias_mg: f64,
    /// Scale-factor error Sᵢᵢ − 1, ± ppm (A-30: 100).
    pub scale_error_ppm: f64,
    /// Misalignment Sᵢⱼ, ± mrad (not on the datasheet; 1 mrad by default).
    pub misalignment_mrad: f64,
    /// Pendulosity χ, ± µg/g² (not on the datasheet; `None`: reported without a verdict).
    pub pendulosity_ug_per_g2: Option<f64>,
}

/// Gyro limits, symmetric ± half-widths in datasheet units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GyroLimits {
    /// Drift independent of acceleration, ± °/h (DNG-15: 45).
    pub bias_deg_per_h: f64,
    /// g-sensitive drift, every element of G, ± (°/h)/g (DNG-15: 5).
    pub g_sensitivity_deg_per_h_per_g: f64,
    /// Scale-factor error Mᵢᵢ − 1, ± % (DNG-15: 690 ± 50 (°/h)/mA → 50/690 = 7.25 %).
    pub scale_error_percent: f64,
    /// Misalignment Mᵢⱼ, ± mrad (not on the datasheet; 1 mrad by default).
    pub misalignment_mrad: f64,
}

/// The limits of one block model, configurable (serde) per block type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorModel {
    /// The block model's name, e.g. "A-30 + DNG-15".
    pub name: String,
    /// Accelerometer limits.
    pub accel: AccelLimits,
    /// Gyro limits.
    pub gyro: GyroLimits,
    /// Coverage factor k of the guard band U = k·u (2 by default).
    pub coverage_k: f64,
}

impl SensorModel {
    /// The thesis's block: A-30 accelerometers, DNG-15 gyros, 1 mrad misalignment limits.
    pub fn a30_dng15() -> Self {
        SensorModel {
            name: "A-30 + DNG-15".into(),
            accel: AccelLimits {
                bias_mg: 10.0,
                scale_error_ppm: 100.0,
                misalignment_mrad: 1.0,
                pendulosity_ug_per_g2: None,
            },
            gyro: GyroLimits {
                bias_deg_per_h: 45.0,
                g_sensitivity_deg_per_h_per_g: 5.0,
                scale_error_percent: 50.0 / 690.0 * 100.0,
                misalignment_mrad: 1.0,
            },
            coverage_k: 2.0,
        }
    }
}

impl Default for SensorModel {
    /// [`SensorModel::a30_dng15`].
    fn default() -> Self {
        Self::a30_dng15()
    }
}

fn record(
    step: &str,
    name: String,
    value: f64,
    u: f64,
    unit: &str,
    half_width: Option<f64>,
    k: f64,
) -> Measurement {
    let limits = half_width.map(Limits::symmetric);
    Measurement {
        step: step.into(),
        channel: None,
        name,
        value,
        unit: unit.into(),
        u,
        limits,
        verdict: limits.map(|l| decide(value, u, l, k)),
    }
}

/// The accelerometer estimate as measurements (step "accelerometer"): per axis i
/// `accel_{i}_bias` (mg), `accel_{i}_scale_error` (ppm), `accel_{i}{j}_misalignment`
/// (mrad, j ≠ i), and `accel_{i}_pendulosity` (µg/g²) if estimated.
pub fn accel_measurements(est: &AccelEstimate, model: &SensorModel) -> Vec<Measurement> {
    const STEP: &str = "accelerometer";
    let k = model.coverage_k;
    let l = &model.accel;
    let s = &est.scale_misalignment;
    let us = est.u_scale_misalignment();
    let ub = est.u_bias_m_per_s2();
    let mut out = Vec::new();
    for i in 0..3 {
        let a = AXIS_NAMES[i];
        let to_mg = MG_PER_M_PER_S2;
        out.push(record(
            STEP,
            format!("accel_{a}_bias"),
            est.bias_m_per_s2[i] * to_mg,
            ub[i] * to_mg,
            "mg",
            Some(l.bias_mg),
            k,
        ));
        out.push(record(
            STEP,
            format!("accel_{a}_scale_error"),
            (s[(i, i)] - 1.0) * 1e6,
            us[(i, i)] * 1e6,
            "ppm",
            Some(l.scale_error_ppm),
            k,
        ));
        for j in (0..3).filter(|&j| j != i) {
            out.push(record(
                STEP,
                format!("accel_{a}{}_misalignment", AXIS_NAMES[j]),
                s[(i, j)] * 1e3,
                us[(i, j)] * 1e3,
                "mrad",
                Some(l.misalignment_mrad),
                k,
            ));
        }
        if let (Some(chi), Some(uchi)) = (est.pendulosity_s2_per_m, est.u_pendulosity_s2_per_m()) {
            // χ·A·A⊥ with A in g: χ_g = χ·g₀ (1/g); in µg/g²: ×1e6.
            let f = G0 * 1e6;
            out.push(record(
                STEP,
                format!("accel_{a}_pendulosity"),
                chi[i] * f,
                uchi[i] * f,
                "µg/g²",
                l.pendulosity_ug_per_g2,
                k,
            ));
        }
    }
    out
}

/// The gyro estimate as measurements (step "gyro"): per axis i `gyro_{i}_bias` (°/h),
/// `gyro_{i}_scale_error` (%), `gyro_{i}{j}_misalignment` (mrad, j ≠ i) and
/// `gyro_{i}{j}_g_sensitivity` ((°/h)/g; j = i only with the per-axis model).
pub fn gyro_measurements(est: &GyroEstimate, model: &SensorModel) -> Vec<Measurement> {
    const STEP: &str = "gyro";
    let k = model.coverage_k;
    let l = &model.gyro;
    let m = &est.scale_misalignment;
    let um = est.u_scale_misalignment();
    let ub = est.u_bias_rad_per_s();
    let gs = &est.g_sensitivity_rad_per_s_per_m_per_s2;
    let ug = est.u_g_sensitivity_rad_per_s_per_m_per_s2();
    let to_gs = DEG_PER_H_PER_RAD_PER_S * G0;
    let mut out = Vec::new();
    for i in 0..3 {
        let a = AXIS_NAMES[i];
        out.push(record(
            STEP,
            format!("gyro_{a}_bias"),
            est.bias_rad_per_s[i] * DEG_PER_H_PER_RAD_PER_S,
            ub[i] * DEG_PER_H_PER_RAD_PER_S,
            "°/h",
            Some(l.bias_deg_per_h),
            k,
        ));
        out.push(record(
            STEP,
            format!("gyro_{a}_scale_error"),
            (m[(i, i)] - 1.0) * 100.0,
            um[(i, i)] * 100.0,
            "%",
            Some(l.scale_error_percent),
            k,
        ));
        for j in (0..3).filter(|&j| j != i) {
            out.push(record(
                STEP,
                format!("gyro_{a}{}_misalignment", AXIS_NAMES[j]),
                m[(i, j)] * 1e3,
                um[(i, j)] * 1e3,
                "mrad",
                Some(l.misalignment_mrad),
                k,
            ));
        }
        for j in 0..3 {
            if j != i && est.g_sensitivity_model == GSensitivityModel::PerAxis {
                continue;
            }
            out.push(record(
                STEP,
                format!("gyro_{a}{}_g_sensitivity", AXIS_NAMES[j]),
                gs[(i, j)] * to_gs,
                ug[(i, j)] * to_gs,
                "(°/h)/g",
                Some(l.g_sensitivity_deg_per_h_per_g),
                k,
            ));
        }
    }
    out
}
