//! What the CLI prints: progress bars, the end-of-run summary, tables, `--truth-out` rows.

use std::fmt::Write as _;
use std::path::Path;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::Serialize;
use strapcal_drivers::mock::BlockSpec;
use strapcal_procedures::sensor::{
    DEG_PER_H_PER_RAD_PER_S as DEG_H_PER_RAD_S, MG_PER_M_PER_S2 as MG_PER_MPS2,
};

use crate::station::{Progress, RunReport};
use crate::storage::{CoefficientsView, RunSummary};

/// Progress bars, one per board.
pub struct Bars {
    multi: MultiProgress,
}

impl Default for Bars {
    fn default() -> Self {
        Self::new()
    }
}

impl Bars {
    /// Bars drawn on stderr.
    pub fn new() -> Self {
        Self {
            multi: MultiProgress::new(),
        }
    }

    /// The bar of board `index`.
    pub fn bar(&self, index: usize, board: &str) -> BoardBar {
        let bar = self.multi.add(ProgressBar::new(0));
        let style =
            ProgressStyle::with_template("{prefix:>12} {msg:<26} [{bar:30}] {pos}/{len} samples")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(format!("board {}", index + 1));
        bar.set_message(board.to_owned());
        BoardBar { bar }
    }
}

/// One board's progress bar.
pub struct BoardBar {
    bar: ProgressBar,
}

impl Progress for BoardBar {
    fn begin(&self, step: &str, total_samples: u64) {
        self.bar.set_message(step.to_owned());
        self.bar.set_length(total_samples);
        self.bar.set_position(0);
    }
    fn advance(&self, samples: u64) {
        self.bar.inc(samples);
    }
    fn finish(&self, message: &str) {
        self.bar.finish_with_message(message.to_owned());
    }
}

/// The end-of-run summary: one block per board, coefficients with uncertainties.
pub fn summary(reports: &[(RunReport, Option<BlockSpec>)], db: &Path) -> String {
    let mut out = String::new();
    for (r, _) in reports {
        let serial = r.serial.as_ref().map_or("?", |s| s.as_str());
        let run = r.run_id.map_or("-".to_owned(), |id| id.to_string());
        let _ = writeln!(
            out,
            "\n{serial}  run {run}  {}  ({})",
            r.status.as_str().to_uppercase(),
            r.board
        );
        if let Some(reason) = &r.reason {
            let _ = writeln!(out, "  reason: {reason}");
        }
        if let Some(output) = &r.output {
            let _ = writeln!(
                out,
                "  {:<6} {:>14} {:>10} {:>16} {:>10}",
                "chan", "offset [µV]", "u [µV]", "gain − 1 [ppm]", "u [ppm]"
            );
            for c in &output.coefficients {
                let _ = writeln!(
                    out,
                    "  {:<6} {:>14.3} {:>10.3} {:>16.3} {:>10.3}",
                    c.name,
                    c.offset_v * 1e6,
                    c.offset_u_v * 1e6,
                    (c.gain - 1.0) * 1e6,
                    c.gain_u * 1e6
                );
            }
            let _ = writeln!(out, "  N = {} cycles per stage", output.plan.cycles);
        }
        if let Some(sensors) = &r.sensors {
            sensor_summary(&mut out, sensors);
        }
        for e in r.log.events.iter().filter(|e| e.kind == "noise") {
            let _ = writeln!(
                out,
                "  {:<6} {}",
                e.channel.as_deref().unwrap_or("-"),
                e.message
            );
        }
        let verdicts = r
            .log
            .measurements
            .iter()
            .filter_map(|m| m.verdict.as_deref());
        let (mut pass, mut marginal, mut fail) = (0, 0, 0);
        for v in verdicts {
            match v {
                "pass" => pass += 1,
                "marginal" => marginal += 1,
                _ => fail += 1,
            }
        }
        if pass + marginal + fail > 0 {
            let _ = writeln!(
                out,
                "  verification: {pass} pass, {marginal} marginal, {fail} fail"
            );
        }
        let rejected = r
            .log
            .events
            .iter()
            .filter(|e| e.kind == "stage_rejected")
            .count();
        if rejected > 0 {
            let _ = writeln!(
                out,
                "  {rejected} stage value(s) rejected as outliers (see history)"
            );
        }
    }
    let passed = reports
        .iter()
        .filter(|(r, _)| r.status.as_str() == "passed")
        .count();
    // Only a run that was begun is in the database: a board that never identified has none.
    let stored = reports.iter().filter(|(r, _)| r.run_id.is_some()).count();
    let where_ = match stored {
        0 => "nothing stored (no run was begun)".to_owned(),
        n if n == reports.len() => format!("stored in {}", db.display()),
        n => format!(
            "{n} stored in {} ({} never began a run)",
            db.display(),
            reports.len() - n
        ),
    };
    let _ = writeln!(
        out,
        "\n{passed} of {} run(s) passed; {where_}",
        reports.len()
    );
    out
}

fn sensor_summary(out: &mut String, s: &crate::station::sensor_run::SensorRunOutput) {
    if let Some(a) = &s.accel {
        let (u, us) = (a.u_bias_m_per_s2(), a.u_scale_misalignment());
        let rows = std::array::from_fn(|i| {
            [
                a.bias_m_per_s2[i] * MG_PER_MPS2,
                u[i] * MG_PER_MPS2,
                (a.scale_misalignment[(i, i)] - 1.0) * 1e6,
                us[(i, i)] * 1e6,
            ]
        });
        triad_table(
            out,
            ["accel", "bias [mg]", "u [mg]", "scale err [ppm]", "u [ppm]"],
            &rows,
        );
    }
    if let Some(g) = &s.gyro {
        let (u, um) = (g.u_bias_rad_per_s(), g.u_scale_misalignment());
        let rows = std::array::from_fn(|i| {
            [
                g.bias_rad_per_s[i] * DEG_H_PER_RAD_S,
                u[i] * DEG_H_PER_RAD_S,
                (g.scale_misalignment[(i, i)] - 1.0) * 100.0,
                um[(i, i)] * 100.0,
            ]
        });
        triad_table(
            out,
            ["gyro", "bias [°/h]", "u [°/h]", "scale err [%]", "u [%]"],
            &rows,
        );
    }
}

/// A header and one row per axis: bias, u, scale error, u (already in display units).
fn triad_table(out: &mut String, header: [&str; 5], rows: &[[f64; 4]; 3]) {
    let [name, b, ub, k, uk] = header;
    let _ = writeln!(out, "  {name:<6} {b:>14} {ub:>10} {k:>16} {uk:>10}");
    for (axis, r) in ["x", "y", "z"].iter().zip(rows) {
        let _ = writeln!(
            out,
            "  {axis:<6} {:>14.4} {:>10.4} {:>16.4} {:>10.5}",
            r[0], r[1], r[2], r[3]
        );
    }
}

/// The current coefficients as a table.
pub fn coefficients_table(view: &CoefficientsView) -> String {
    let mut out = format!(
        "{}  run {}  calibrated {}\n",
        view.serial, view.run_id, view.calibrated_at
    );
    let _ = writeln!(
        out,
        "{:>5} {:<6} {:>14} {:>12} {:>14} {:>12}",
        "index", "name", "offset_v", "offset_u_v", "gain", "gain_u"
    );
    for c in &view.channels {
        let _ = writeln!(
            out,
            "{:>5} {:<6} {:>14.6e} {:>12.3e} {:>14.9} {:>12.3e}",
            c.index, c.name, c.offset_v, c.offset_u_v, c.gain, c.gain_u
        );
    }
    if let Some(a) = &view.accelerometer {
        let e = &a.estimate;
        let _ = writeln!(
            out,
            "\naccelerometer  run {}  calibrated {}  ({} model, g = {} m/s²)",
            a.run_id, a.calibrated_at, e.model, e.gravity_mps2
        );
        sensor_rows(
            &mut out,
            "b [m/s²]",
            &e.bias_mps2,
            &e.bias_u_mps2,
            &e.scale_misalignment,
            &e.scale_misalignment_u,
        );
    }
    if let Some(g) = &view.gyro {
        let e = &g.estimate;
        let _ = writeln!(
            out,
            "\ngyro  run {}  calibrated {}  (G {}, latitude {}°)",
            g.run_id, g.calibrated_at, e.g_sensitivity_model, e.latitude_deg
        );
        sensor_rows(
            &mut out,
            "b [rad/s]",
            &e.bias_rad_s,
            &e.bias_u_rad_s,
            &e.scale_misalignment,
            &e.scale_misalignment_u,
        );
        let _ = writeln!(out, "{:>5} {:>40}", "axis", "G [(rad/s)/(m/s²)] row");
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            let row = e.g_sensitivity_rad_s_per_mps2[i];
            let _ = writeln!(
                out,
                "{axis:>5} {:>13.5e} {:>13.5e} {:>13.5e}",
                row[0], row[1], row[2]
            );
        }
    }
    out
}

/// One triad: per axis the bias ± u and the matrix row ± u.
fn sensor_rows(
    out: &mut String,
    bias_header: &str,
    bias: &[f64; 3],
    u_bias: &[f64; 3],
    matrix: &[[f64; 3]; 3],
    u_matrix: &[[f64; 3]; 3],
) {
    let _ = writeln!(
        out,
        "{:>5} {:>14} {:>11}   {:>44}",
        "axis", bias_header, "u", "scale / misalignment row (± u)"
    );
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        let row = (0..3)
            .map(|j| format!("{:.8} ±{:.1e}", matrix[i][j], u_matrix[i][j]))
            .collect::<Vec<_>>()
            .join("  ");
        let _ = writeln!(
            out,
            "{axis:>5} {:>14.6e} {:>11.2e}   {row}",
            bias[i], u_bias[i]
        );
    }
}

/// The run history as a table.
pub fn history_table(runs: &[RunSummary]) -> String {
    let mut out = format!(
        "{:>5} {:<9} {:<25} {:<11} {}\n",
        "run", "procedure", "started", "status", "reason"
    );
    for r in runs {
        let current = if r.is_current { " (current)" } else { "" };
        let _ = writeln!(
            out,
            "{:>5} {:<9} {:<25} {:<11} {}{current}",
            r.id,
            r.procedure,
            r.started_at,
            r.status.as_str(),
            r.reason.as_deref().unwrap_or("")
        );
    }
    out
}

/// One `--truth-out` row.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TruthRow {
    /// `<serial>/<channel>.offset_v` or `<serial>/<channel>.gain` (serial omitted for one block).
    pub coefficient: String,
    /// The station's estimate.
    pub estimate: f64,
    /// The simulated block's true value.
    pub truth: f64,
    /// The estimate's standard uncertainty.
    pub u: f64,
}

/// Estimate vs truth for every estimated coefficient of every passed simulated block:
/// channel offsets and gains, and the accelerometer / gyro parameters
/// (`accelerometer.S_xy`, `gyro.b_z`, ...) for a station converting with `g_unit_mps2`.
pub fn truth_rows(reports: &[(RunReport, Option<BlockSpec>)], g_unit_mps2: f64) -> Vec<TruthRow> {
    let several = reports.len() > 1;
    let mut rows = Vec::new();
    for (r, spec) in reports {
        let Some(spec) = spec else {
            continue;
        };
        let prefix = if several {
            format!("{}/", spec.serial)
        } else {
            String::new()
        };
        if let (Some(sensors), Some(t)) = (&r.sensors, spec.sensor_truth(g_unit_mps2)) {
            if let Some(a) = &sensors.accel {
                let truth = (0..9)
                    .map(|k| t.accel_scale_misalignment[(k / 3, k % 3)])
                    .chain(t.accel_bias_mps2.iter().copied())
                    // χ, if estimated: the simulated accelerometers have no pendulosity.
                    .chain(std::iter::repeat(0.0));
                for (p, truth) in a.parameters.iter().zip(truth) {
                    rows.push(TruthRow {
                        coefficient: format!("{prefix}accelerometer.{}", p.name),
                        estimate: p.value,
                        truth,
                        u: p.u,
                    });
                }
            }
            if let Some(g) = &sensors.gyro {
                let g_truth: Vec<f64> = match g.g_sensitivity_model {
                    strapcal_procedures::sensor::GSensitivityModel::Full => (0..9)
                        .map(|k| t.gyro_g_sensitivity_rad_s_per_mps2[(k / 3, k % 3)])
                        .collect(),
                    strapcal_procedures::sensor::GSensitivityModel::PerAxis => (0..3)
                        .map(|i| t.gyro_g_sensitivity_rad_s_per_mps2[(i, i)])
                        .collect(),
                };
                let truth = (0..9)
                    .map(|k| t.gyro_scale_misalignment[(k / 3, k % 3)])
                    .chain(t.gyro_bias_rad_s.iter().copied())
                    .chain(g_truth);
                for (p, truth) in g.parameters.iter().zip(truth) {
                    rows.push(TruthRow {
                        coefficient: format!("{prefix}gyro.{}", p.name),
                        estimate: p.value,
                        truth,
                        u: p.u,
                    });
                }
            }
        }
        let Some(output) = &r.output else {
            continue;
        };
        let truth = spec.true_channel_coefficients();
        for c in &output.coefficients {
            let Some(t) = truth.get(c.index as usize) else {
                continue;
            };
            rows.push(TruthRow {
                coefficient: format!("{prefix}{}.offset_v", c.name),
                estimate: c.offset_v,
                truth: t.offset_v,
                u: c.offset_u_v,
            });
            rows.push(TruthRow {
                coefficient: format!("{prefix}{}.gain", c.name),
                estimate: c.gain,
                truth: t.gain,
                u: c.gain_u,
            });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::station::channel_run::RunLog;
    use crate::storage::RunStatus;

    fn report(run_id: Option<i64>, status: RunStatus) -> (RunReport, Option<BlockSpec>) {
        let report = RunReport {
            board: "serial:/dev/pts/9".into(),
            serial: None,
            run_id,
            status,
            reason: Some("step identify: no answer".into()),
            channel_names: Vec::new(),
            output: None,
            sensors: None,
            log: RunLog::default(),
        };
        (report, None)
    }

    #[test]
    fn the_summary_says_stored_only_for_runs_that_were_stored() {
        let db = Path::new("x.db");
        let none = summary(&[report(None, RunStatus::Aborted)], db);
        assert!(!none.contains("stored in"), "{none}");
        assert!(none.contains("nothing stored"), "{none}");
        let one = summary(
            &[
                report(Some(3), RunStatus::Failed),
                report(None, RunStatus::Aborted),
            ],
            db,
        );
        assert!(
            one.contains("1 stored in x.db (1 never began a run)"),
            "{one}"
        );
        let all = summary(&[report(Some(3), RunStatus::Failed)], db);
        assert!(all.contains("; stored in x.db"), "{all}");
    }
}
