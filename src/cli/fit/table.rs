//! The text output of `strapcal fit` (`--format text`): a header naming the file, block
//! and site, the parameter table in datasheet units and the residual of every segment.

use std::path::Path;

use strapcal_procedures::sensor::Site;

use crate::sensor_csv::SensorCsv;
use crate::storage::ResidualView;

pub(super) fn header(path: &Path, csv: &SensorCsv, site: &Site, g: f64) -> String {
    let mut t = format!("{}", path.display());
    if let Some(serial) = &csv.metadata.serial {
        t.push_str(&format!(", block {serial}"));
    }
    if let Some(run) = csv.metadata.run_id {
        t.push_str(&format!(", run {run}"));
    }
    t.push_str(&format!(
        "\nsite {}° N, {} m, g = {g} m/s²; {} segment(s)\n",
        site.latitude_deg,
        site.height_m,
        csv.segments.len()
    ));
    t
}

pub(super) fn parameter_table<'a>(
    t: &mut String,
    rows: impl Iterator<Item = (&'a str, f64, f64, &'a str)>,
) {
    t.push_str(&format!(
        "{:<28} {:>14}   {:<12} {}\n",
        "parameter", "value", "± u", "unit"
    ));
    for (name, value, u, unit) in rows {
        t.push_str(&format!("{name:<28} {value:>14.4} ± {u:<12.4} {unit}\n"));
    }
}

pub(super) fn residual_table(t: &mut String, residuals: &[ResidualView], scale: f64, unit: &str) {
    t.push_str(&format!(
        "residuals ({unit}; fit: fit residuals, verify: verification residuals)\n"
    ));
    t.push_str(&format!(
        "{:>8} {:<7} {:>24} {:>24} {:>24}\n",
        "segment", "use", "x ± u", "y ± u", "z ± u"
    ));
    for r in residuals {
        let cell = |i: usize| format!("{:.4} ± {:.4}", r.value[i] * scale, r.u[i] * scale);
        t.push_str(&format!(
            "{:>8} {:<7} {:>24} {:>24} {:>24}\n",
            r.segment,
            r.use_,
            cell(0),
            cell(1),
            cell(2)
        ));
    }
}
