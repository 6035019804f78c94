//! What the CLI prints: progress bars, the end-of-run summary, tables, `--truth-out` rows.
//!
//! Tables take their column widths from their content ([`table::Table`]); colour is left
//! to the log lines, and only on a terminal ([`stderr_colors`]).

pub mod table;

use std::fmt::Write as _;
use std::path::Path;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::Serialize;
use strapcal_drivers::mock::BlockSpec;
use strapcal_procedures::sensor::{
    DEG_PER_H_PER_RAD_PER_S as DEG_H_PER_RAD_S, MG_PER_M_PER_S2 as MG_PER_MPS2,
};

use crate::station::{Progress, RunReport};
use crate::storage::{CoefficientsView, NvmState, NvmView, RunStatus, RunSummary};
use table::Table;

/// Whether log lines on stderr may carry ANSI colours: only when stderr is a terminal and
/// `NO_COLOR` is unset or empty (<https://no-color.org>). The progress bars use no colour, and
/// indicatif draws nothing when stderr is not a terminal.
pub fn stderr_colors() -> bool {
    use std::io::IsTerminal;
    colors_allowed(std::env::var_os("NO_COLOR").as_deref()) && std::io::stderr().is_terminal()
}

/// `NO_COLOR` with any non-empty value disables colour.
fn colors_allowed(no_color: Option<&std::ffi::OsStr>) -> bool {
    no_color.is_none_or(|v| v.is_empty())
}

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
        if let Some(state) = r.log.nvm_state {
            let _ = writeln!(out, "  nvm: {}", nvm_outcome(state));
        }
        if let Some(a) = &r.acceptance {
            let run = a.run_id.map_or("-".to_owned(), |id| id.to_string());
            let verdict = match a.status {
                RunStatus::Passed => "accepted".to_owned(),
                _ => a.reason.clone().unwrap_or_else(|| a.status.as_str().into()),
            };
            let _ = writeln!(out, "  acceptance (run {run}): {verdict}");
        }
        if let Some(output) = &r.output {
            let mut t = Table::new(
                "  ",
                &["chan", "offset [µV]", "u [µV]", "gain − 1 [ppm]", "u [ppm]"],
            );
            for c in &output.coefficients {
                t.row([
                    c.name.clone(),
                    format!("{:+.3}", c.offset_v * 1e6),
                    format!("{:.3}", c.offset_u_v * 1e6),
                    format!("{:+.3}", (c.gain - 1.0) * 1e6),
                    format!("{:.3}", c.gain_u * 1e6),
                ]);
            }
            t.render(&mut out);
            let _ = writeln!(out, "  N = {} cycles per stage", output.plan.cycles);
        }
        if let Some(sensors) = &r.sensors {
            sensor_summary(&mut out, sensors);
        }
        let mut noise = Table::new("  ", &["chan", "noise"]);
        for e in r.log.events.iter().filter(|e| e.kind == "noise") {
            noise.row([
                e.channel.clone().unwrap_or_else(|| "-".into()),
                e.message.clone(),
            ]);
        }
        if r.log.events.iter().any(|e| e.kind == "noise") {
            noise.render(&mut out);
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
    let mut t = Table::new("  ", &header);
    for (axis, r) in ["x", "y", "z"].iter().zip(rows) {
        t.row([
            (*axis).to_owned(),
            format!("{:+.4}", r[0]),
            format!("{:.4}", r[1]),
            format!("{:+.4}", r[2]),
            format!("{:.5}", r[3]),
        ]);
    }
    t.render(out);
}

/// What a run left in the block's NVM, for the end-of-run summary.
fn nvm_outcome(state: NvmState) -> &'static str {
    match state {
        NvmState::New => "new (the new set is in the block, read back bit for bit)",
        NvmState::Restored => {
            "restored (the new set did not verify; the previous contents are back, read back)"
        }
        NvmState::Unverified => {
            "UNVERIFIED (neither the new set nor the previous contents could be verified: the \
             block's NVM matches no stored set)"
        }
    }
}

/// The NVM line of the coefficients table: plain about a block that does not hold the set.
fn nvm_line(nvm: Option<&NvmView>) -> String {
    match nvm {
        None => "nvm: no run of this station wrote the block's NVM\n".to_owned(),
        Some(v) if v.holds_current_set => {
            format!("nvm: {} (run {}): {}\n", v.state, v.run_id, v.message)
        }
        Some(v) => format!(
            "WARNING: the block's NVM does not hold this set — nvm {} (run {}): {}\n",
            v.state, v.run_id, v.message
        ),
    }
}

/// The current coefficients as a table.
pub fn coefficients_table(view: &CoefficientsView) -> String {
    let mut out = format!(
        "{}  run {}  calibrated {}\n",
        view.serial, view.run_id, view.calibrated_at
    );
    out.push_str(&nvm_line(view.nvm.as_ref()));
    let mut t = Table::new(
        "",
        &["index", "name", "offset_v", "offset_u_v", "gain", "gain_u"],
    );
    for c in &view.channels {
        t.row([
            c.index.to_string(),
            c.name.clone(),
            format!("{:+.6e}", c.offset_v),
            format!("{:.3e}", c.offset_u_v),
            format!("{:.9}", c.gain),
            format!("{:.3e}", c.gain_u),
        ]);
    }
    t.render(&mut out);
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
    if let Some(t) = &view.thermal {
        let orders = |g: &crate::storage::ThermalGroupView| {
            let max = g.model.parameters.iter().map(|p| p.order).max();
            max.unwrap_or(0)
        };
        let _ = writeln!(
            out,
            "
thermal  run {}  calibrated {}  ({} method, {:.2} … {:.2} °C, T0 = {} °C, \
             orders ≤ {}/{}/{}; `strapcal compensate {} --temperature T`)",
            t.run_id,
            t.calibrated_at,
            t.set.method,
            t.set.range_c[0],
            t.set.range_c[1],
            t.set.t0_c,
            orders(&t.set.accelerometer),
            orders(&t.set.gyro),
            orders(&t.set.channels),
            view.serial
        );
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
    let mut t = Table::new(
        "",
        &["run", "procedure", "started", "status", "nvm", "reason"],
    );
    for r in runs {
        let reason = r.reason.iter().map(String::as_str);
        let current = r.is_current.then_some("(current)");
        t.row([
            r.id.to_string(),
            r.procedure.clone(),
            r.started_at.clone(),
            r.status.as_str().to_owned(),
            r.nvm_state.map_or("-", NvmState::as_str).to_owned(),
            reason.chain(current).collect::<Vec<_>>().join(" "),
        ]);
    }
    let mut out = String::new();
    t.render(&mut out);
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
            model_write: None,
            acceptance: None,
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

    #[test]
    fn no_color_with_any_non_empty_value_disables_colour() {
        assert!(colors_allowed(None));
        assert!(colors_allowed(Some("".as_ref())));
        assert!(!colors_allowed(Some("1".as_ref())));
        assert!(!colors_allowed(Some("false".as_ref())));
    }
}
