//! The device page's accelerometer and gyro tables: the current sensor sets in datasheet
//! units (mg, ppm, mrad, °/h, %, (°/h)/g) with their uncertainties, and the verification
//! residuals.
//!
//! The stored estimates are SI (m/s², rad/s, dimensionless S and M); conversions happen only
//! here. Text from the database is HTML-escaped; numbers are formatted.

use html_escape::encode_text as text;

use super::page::time;
use crate::storage::{AccelerometerEstimateView, GyroEstimateView, ResidualView, SensorSetView};
use strapcal_procedures::sensor::DEG_PER_H_PER_RAD_PER_S as DEG_PER_H_PER_RAD_S;

/// Standard gravity, m/s² per g.
const G0_MPS2: f64 = 9.80665;

const AXES: [&str; 3] = ["x", "y", "z"];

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

/// The current accelerometer and gyro sets, or a note that there are none.
pub(super) fn sensor_tables(
    accelerometer: Option<&SensorSetView<AccelerometerEstimateView>>,
    gyro: Option<&SensorSetView<GyroEstimateView>>,
) -> String {
    let mut out = String::new();
    match accelerometer {
        Some(set) => out.push_str(&accelerometer_tables(set)),
        None => out.push_str("<p class=\"empty\">No current accelerometer set.</p>\n"),
    }
    match gyro {
        Some(set) => out.push_str(&gyro_tables(set)),
        None => out.push_str("<p class=\"empty\">No current gyro set.</p>\n"),
    }
    let accel_verify = accelerometer.map(|s| verify(&s.estimate.residuals));
    let gyro_verify = gyro.map(|s| verify(&s.estimate.residuals));
    if accel_verify.as_ref().is_some_and(|r| !r.is_empty())
        || gyro_verify.as_ref().is_some_and(|r| !r.is_empty())
    {
        out.push_str(&residual_table(
            accel_verify.unwrap_or_default(),
            gyro_verify.unwrap_or_default(),
        ));
    }
    out
}

/// A one-line mention of the current sensor sets, for the overview page.
pub(super) fn sensor_summary(
    accelerometer: Option<&SensorSetView<AccelerometerEstimateView>>,
    gyro: Option<&SensorSetView<GyroEstimateView>>,
) -> String {
    let mut parts = Vec::new();
    if let Some(set) = accelerometer {
        parts.push(format!(
            "accelerometer set of run <a href=\"/api/runs/{run}\">#{run}</a>",
            run = set.run_id
        ));
    }
    if let Some(set) = gyro {
        parts.push(format!(
            "gyro set of run <a href=\"/api/runs/{run}\">#{run}</a>",
            run = set.run_id
        ));
    }
    if parts.is_empty() {
        return String::new();
    }
    format!("<p class=\"meta\">Current {}.</p>\n", parts.join(" · "))
}

fn accelerometer_tables(set: &SensorSetView<AccelerometerEstimateView>) -> String {
    let e = &set.estimate;
    let mut out = format!(
        "<table class=\"sensor accelerometer\">\n<caption>Current accelerometer set — run \
         <a href=\"/api/runs/{run}\">#{run}</a>, calibrated {at}; model {model}, \
         g = {g:.5} m/s², noise {noise}. f<sub>meas</sub> = S·a + b; u = uncertainty.</caption>\n\
         <thead><tr><th>axis</th><th>bias (mg)</th><th>± u (mg)</th>{chi_head}</tr></thead>\n\
         <tbody>\n",
        run = set.run_id,
        at = time(&set.calibrated_at),
        model = text(&e.model),
        g = e.gravity_mps2,
        noise = text(&e.noise),
        chi_head = if e.pendulosity_s2_per_m.is_some() {
            "<th>χ (s²/m)</th><th>± u (s²/m)</th>"
        } else {
            ""
        },
    );
    for (i, axis) in AXES.iter().enumerate() {
        let chi = match (&e.pendulosity_s2_per_m, &e.pendulosity_u_s2_per_m) {
            (Some(chi), u) => format!(
                "<td class=\"num\">{:+.3e}</td><td class=\"num u\">{}</td>",
                chi[i],
                u.map(|u| format!("{:.3e}", u[i])).unwrap_or_default()
            ),
            (None, _) => String::new(),
        };
        out.push_str(&format!(
            "<tr><td>{axis}</td><td class=\"num\">{:+.4}</td><td class=\"num u\">{:.4}</td>{chi}</tr>\n",
            mg(e.bias_mps2[i]),
            mg(e.bias_u_mps2[i]),
        ));
    }
    out.push_str("</tbody>\n</table>\n");
    out.push_str(&scale_misalignment_table(
        "accelerometer",
        &e.scale_misalignment,
        &e.scale_misalignment_u,
        "ppm",
        1e6,
    ));
    out
}

fn gyro_tables(set: &SensorSetView<GyroEstimateView>) -> String {
    let e = &set.estimate;
    let mut out = format!(
        "<table class=\"sensor gyro\">\n<caption>Current gyro set — run \
         <a href=\"/api/runs/{run}\">#{run}</a>, calibrated {at}; g-sensitivity {model}, \
         latitude {lat:.4}°, height {h:.1} m, noise {noise}. ω<sub>meas</sub> = M·ω + b + G·a; \
         u = uncertainty.</caption>\n\
         <thead><tr><th>axis</th><th>bias (°/h)</th><th>± u (°/h)</th></tr></thead>\n<tbody>\n",
        run = set.run_id,
        at = time(&set.calibrated_at),
        model = text(&e.g_sensitivity_model),
        lat = e.latitude_deg,
        h = e.height_m,
        noise = text(&e.noise),
    );
    for (i, axis) in AXES.iter().enumerate() {
        out.push_str(&format!(
            "<tr><td>{axis}</td><td class=\"num\">{:+.4}</td><td class=\"num u\">{:.4}</td></tr>\n",
            deg_per_h(e.bias_rad_s[i]),
            deg_per_h(e.bias_u_rad_s[i]),
        ));
    }
    out.push_str("</tbody>\n</table>\n");
    out.push_str(&scale_misalignment_table(
        "gyro",
        &e.scale_misalignment,
        &e.scale_misalignment_u,
        "%",
        1e2,
    ));
    let per_axis = e.g_sensitivity_model == "per_axis";
    let mut g = String::from(
        "<table class=\"sensor matrix\">\n<caption>Gyro g-sensitivity G, (°/h)/g: row = gyro, \
         column = acceleration axis; value ± u.</caption>\n\
         <thead><tr><th></th><th>a<sub>x</sub></th><th>a<sub>y</sub></th><th>a<sub>z</sub></th>\
         </tr></thead>\n<tbody>\n",
    );
    for (i, axis) in AXES.iter().enumerate() {
        g.push_str(&format!("<tr><th>{axis}</th>"));
        for j in 0..3 {
            if per_axis && i != j {
                g.push_str("<td class=\"num\">—</td>");
            } else {
                g.push_str(&cell(
                    deg_per_h_per_g(e.g_sensitivity_rad_s_per_mps2[i][j]),
                    deg_per_h_per_g(e.g_sensitivity_u_rad_s_per_mps2[i][j]),
                    4,
                ));
            }
        }
        g.push_str("</tr>\n");
    }
    g.push_str("</tbody>\n</table>\n");
    out.push_str(&g);
    out
}

/// S or M as a 3×3 table: scale error on the diagonal ((S_ii − 1) × `scale`, in
/// `scale_unit`), misalignment off it (S_ij in mrad).
fn scale_misalignment_table(
    sensor: &str,
    s: &[[f64; 3]; 3],
    u: &[[f64; 3]; 3],
    scale_unit: &str,
    scale: f64,
) -> String {
    let mut out = format!(
        "<table class=\"sensor matrix\">\n<caption>{sensor} scale factor error ({scale_unit}, \
         diagonal) and misalignment (mrad, off-diagonal): row = sensor, column = input axis; \
         value ± u.</caption>\n\
         <thead><tr><th></th><th>x</th><th>y</th><th>z</th></tr></thead>\n<tbody>\n",
        sensor = text(sensor),
        scale_unit = text(scale_unit),
    );
    for (i, axis) in AXES.iter().enumerate() {
        out.push_str(&format!("<tr><th>{axis}</th>"));
        for j in 0..3 {
            out.push_str(&if i == j {
                cell((s[i][i] - 1.0) * scale, u[i][i] * scale, 4)
            } else {
                cell(s[i][j] * 1e3, u[i][j] * 1e3, 4)
            });
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody>\n</table>\n");
    out
}

/// One `value ± u` cell.
fn cell(value: f64, u: f64, decimals: usize) -> String {
    format!("<td class=\"num\">{value:+.decimals$} <span class=\"u\">± {u:.decimals$}</span></td>")
}

fn verify(residuals: &[ResidualView]) -> Vec<&ResidualView> {
    residuals.iter().filter(|r| r.use_ == "verify").collect()
}

/// The verification residuals (measured − predicted at segments kept out of the fit).
fn residual_table(accel: Vec<&ResidualView>, gyro: Vec<&ResidualView>) -> String {
    let mut out = String::from(
        "<table class=\"sensor residuals\">\n<caption>Verification residuals (measured − \
         predicted at segments kept out of the fit), value ± u.</caption>\n\
         <thead><tr><th>segment</th><th>sensor</th><th>unit</th><th>x</th><th>y</th><th>z</th>\
         </tr></thead>\n<tbody>\n",
    );
    let rows = accel
        .into_iter()
        .map(|r| (r, "accelerometer", "mg", mg as fn(f64) -> f64))
        .chain(
            gyro.into_iter()
                .map(|r| (r, "gyro", "°/h", deg_per_h as fn(f64) -> f64)),
        );
    for (r, sensor, unit, convert) in rows {
        out.push_str(&format!(
            "<tr><td>{}</td><td>{sensor}</td><td>{unit}</td>",
            r.segment
        ));
        for k in 0..3 {
            out.push_str(&cell(convert(r.value[k]), convert(r.u[k]), 4));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody>\n</table>\n");
    out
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
            cell(1.5, 0.25, 2),
            "<td class=\"num\">+1.50 <span class=\"u\">± 0.25</span></td>"
        );
    }
}
