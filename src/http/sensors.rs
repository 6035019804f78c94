//! The device page's accelerometer and gyro tables as display rows: the current sensor sets
//! in datasheet units (mg, ppm, mrad, °/h, %, (°/h)/g) with their uncertainties, and the
//! verification residuals, formatted here and laid out by `web/templates/device.html` and
//! `web/templates/run.html` (each set says whether it is stale: fitted against a channel set
//! that is no longer the device's current one).
//!
//! The stored estimates are SI (m/s², rad/s, dimensionless S and M); conversions happen only
//! here.

use serde::Serialize;

use crate::storage::{AccelerometerEstimateView, GyroEstimateView, ResidualView, SensorSetView};
use strapcal_procedures::sensor::DEG_PER_H_PER_RAD_PER_S as DEG_PER_H_PER_RAD_S;

/// Standard gravity, m/s² per g.
const G0_MPS2: f64 = 9.80665;

const AXES: [&str; 3] = ["x", "y", "z"];

/// Decimals of every `value ± u` cell.
const DECIMALS: usize = 4;

/// m/s² → mg.
pub(crate) fn mg(mps2: f64) -> f64 {
    mps2 / G0_MPS2 * 1e3
}

/// rad/s → °/h.
pub(crate) fn deg_per_h(rad_s: f64) -> f64 {
    rad_s * DEG_PER_H_PER_RAD_S
}

/// (rad/s)/(m/s²) → (°/h)/g.
pub(crate) fn deg_per_h_per_g(rad_s_per_mps2: f64) -> f64 {
    rad_s_per_mps2 * DEG_PER_H_PER_RAD_S * G0_MPS2
}

/// A `value ± u` cell, formatted.
#[derive(Debug, Serialize, PartialEq)]
pub(super) struct Cell {
    value: String,
    u: String,
}

fn cell(value: f64, u: f64) -> Option<Cell> {
    Some(Cell {
        value: format!("{value:+.DECIMALS$}"),
        u: format!("{u:.DECIMALS$}"),
    })
}

/// A row of a 3×3 matrix (`None`: a term the model does not have, shown as a dash).
#[derive(Debug, Serialize)]
pub(super) struct MatrixRow {
    axis: &'static str,
    cells: [Option<Cell>; 3],
}

/// A 3×3 matrix with its caption.
#[derive(Debug, Serialize)]
pub(super) struct Matrix {
    caption: String,
    rows: Vec<MatrixRow>,
}

/// One axis of a bias table.
#[derive(Debug, Serialize)]
pub(super) struct BiasRow {
    axis: &'static str,
    value: String,
    u: String,
    chi: String,
    chi_u: String,
}

/// The current accelerometer set.
#[derive(Debug, Serialize)]
pub(super) struct AccelerometerTables {
    run_id: i64,
    calibrated_at: String,
    /// Fitted against a channel set that is no longer the device's current one.
    stale: bool,
    /// The run of the channel set it was fitted against.
    channel_run_id: Option<i64>,
    model: String,
    gravity_mps2: String,
    noise: String,
    has_pendulosity: bool,
    bias: Vec<BiasRow>,
    scale_misalignment: Matrix,
}

/// The current gyro set.
#[derive(Debug, Serialize)]
pub(super) struct GyroTables {
    run_id: i64,
    calibrated_at: String,
    /// Fitted against a channel set that is no longer the device's current one.
    stale: bool,
    /// The run of the channel set it was fitted against.
    channel_run_id: Option<i64>,
    model: String,
    latitude_deg: String,
    height_m: String,
    noise: String,
    bias: Vec<BiasRow>,
    scale_misalignment: Matrix,
    g_sensitivity: Matrix,
}

/// One verification residual.
#[derive(Debug, Serialize)]
pub(super) struct ResidualRow {
    segment: u32,
    sensor: &'static str,
    unit: &'static str,
    cells: [Option<Cell>; 3],
}

pub(super) fn accelerometer_tables(
    set: &SensorSetView<AccelerometerEstimateView>,
) -> AccelerometerTables {
    let e = &set.estimate;
    let bias = (0..3)
        .map(|i| {
            let (chi, chi_u) = match (&e.pendulosity_s2_per_m, &e.pendulosity_u_s2_per_m) {
                (Some(chi), u) => (
                    format!("{:+.3e}", chi[i]),
                    u.map(|u| format!("{:.3e}", u[i])).unwrap_or_default(),
                ),
                (None, _) => Default::default(),
            };
            BiasRow {
                axis: AXES[i],
                value: format!("{:+.4}", mg(e.bias_mps2[i])),
                u: format!("{:.4}", mg(e.bias_u_mps2[i])),
                chi,
                chi_u,
            }
        })
        .collect();
    AccelerometerTables {
        run_id: set.run_id,
        calibrated_at: set.calibrated_at.clone(),
        stale: set.stale,
        channel_run_id: set.channel_run_id,
        model: e.model.clone(),
        gravity_mps2: format!("{:.5}", e.gravity_mps2),
        noise: e.noise.clone(),
        has_pendulosity: e.pendulosity_s2_per_m.is_some(),
        bias,
        scale_misalignment: scale_misalignment(
            "accelerometer",
            &e.scale_misalignment,
            &e.scale_misalignment_u,
            "ppm",
            1e6,
        ),
    }
}

pub(super) fn gyro_tables(set: &SensorSetView<GyroEstimateView>) -> GyroTables {
    let e = &set.estimate;
    let bias = (0..3)
        .map(|i| BiasRow {
            axis: AXES[i],
            value: format!("{:+.4}", deg_per_h(e.bias_rad_s[i])),
            u: format!("{:.4}", deg_per_h(e.bias_u_rad_s[i])),
            chi: String::new(),
            chi_u: String::new(),
        })
        .collect();
    let per_axis = e.g_sensitivity_model == "per_axis";
    let g_rows = (0..3)
        .map(|i| MatrixRow {
            axis: AXES[i],
            cells: std::array::from_fn(|j| {
                if per_axis && i != j {
                    None
                } else {
                    cell(
                        deg_per_h_per_g(e.g_sensitivity_rad_s_per_mps2[i][j]),
                        deg_per_h_per_g(e.g_sensitivity_u_rad_s_per_mps2[i][j]),
                    )
                }
            }),
        })
        .collect();
    GyroTables {
        run_id: set.run_id,
        calibrated_at: set.calibrated_at.clone(),
        stale: set.stale,
        channel_run_id: set.channel_run_id,
        model: e.g_sensitivity_model.clone(),
        latitude_deg: format!("{:.4}", e.latitude_deg),
        height_m: format!("{:.1}", e.height_m),
        noise: e.noise.clone(),
        bias,
        scale_misalignment: scale_misalignment(
            "gyro",
            &e.scale_misalignment,
            &e.scale_misalignment_u,
            "%",
            1e2,
        ),
        g_sensitivity: Matrix {
            caption: "Gyro g-sensitivity G, (°/h)/g: row = gyro, column = acceleration axis; \
                      value ± u."
                .into(),
            rows: g_rows,
        },
    }
}

/// S or M as a 3×3 matrix: scale error on the diagonal ((S_ii − 1) × `scale`, in
/// `scale_unit`), misalignment off it (S_ij in mrad).
fn scale_misalignment(
    sensor: &str,
    s: &[[f64; 3]; 3],
    u: &[[f64; 3]; 3],
    scale_unit: &str,
    scale: f64,
) -> Matrix {
    let rows = (0..3)
        .map(|i| MatrixRow {
            axis: AXES[i],
            cells: std::array::from_fn(|j| {
                if i == j {
                    cell((s[i][i] - 1.0) * scale, u[i][i] * scale)
                } else {
                    cell(s[i][j] * 1e3, u[i][j] * 1e3)
                }
            }),
        })
        .collect();
    Matrix {
        caption: format!(
            "{sensor} scale factor error ({scale_unit}, diagonal) and misalignment (mrad, \
             off-diagonal): row = sensor, column = input axis; value ± u."
        ),
        rows,
    }
}

/// The verification residuals (measured − predicted at segments kept out of the fit) of
/// both sets, accelerometer first.
pub(super) fn residual_rows(
    accelerometer: Option<&SensorSetView<AccelerometerEstimateView>>,
    gyro: Option<&SensorSetView<GyroEstimateView>>,
) -> Vec<ResidualRow> {
    let verify = |residuals: &[ResidualView], sensor, unit, convert: fn(f64) -> f64| {
        residuals
            .iter()
            .filter(|r| r.use_ == "verify")
            .map(|r| ResidualRow {
                segment: r.segment,
                sensor,
                unit,
                cells: std::array::from_fn(|k| cell(convert(r.value[k]), convert(r.u[k]))),
            })
            .collect::<Vec<_>>()
    };
    let mut rows = Vec::new();
    if let Some(set) = accelerometer {
        rows.extend(verify(&set.estimate.residuals, "accelerometer", "mg", mg));
    }
    if let Some(set) = gyro {
        rows.extend(verify(&set.estimate.residuals, "gyro", "°/h", deg_per_h));
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_match_the_datasheet_units() {
        assert!((mg(G0_MPS2) - 1e3).abs() < 1e-9);
        // Earth rate 7.292115e-5 rad/s ≈ 15.041 °/h.
        assert!((deg_per_h(7.292115e-5) - 15.0411).abs() < 1e-3);
        assert!((deg_per_h_per_g(1.0 / G0_MPS2) - DEG_PER_H_PER_RAD_S).abs() < 1e-6);
        assert_eq!(
            cell(1.5, 0.25),
            Some(Cell {
                value: "+1.5000".into(),
                u: "0.2500".into()
            })
        );
    }
}
