//! `strapcal noise RUN_ID`: a stored noise run's IEEE 952 terms per channel, in volts and in
//! sensor units (°/√h, °/h, m/s/√h, µg, …; `crate::noise_units`), as a table, the API's JSON
//! or CSV.
//!
//! The terms a noise run stores are in volts; a navigation engineer reads them in sensor units,
//! which come from the device's current sets at the time of asking, named in the output so
//! the figures can be traced.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};

use crate::noise_units::{NoiseChannelUnits, with_sensor_units};
use crate::report::table::Table;
use crate::storage::{NoiseTermView, Store};

/// Output format of `strapcal noise`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NoiseFormat {
    /// A table for people, with the sets the sensor units come from.
    Table,
    /// The JSON of `GET /api/runs/{id}/noise`.
    Json,
    /// One row per channel and term: `channel,term,value,u,unit,significant,sensor_value,
    /// sensor_u,sensor_unit` (the sensor cells empty where there are no sensor units).
    Csv,
}

/// The flags of `strapcal noise`.
#[derive(Debug, Args)]
pub struct NoiseArgs {
    /// The noise run.
    pub run_id: i64,
    /// Output format.
    #[arg(long, value_enum, default_value_t = NoiseFormat::Table)]
    pub format: NoiseFormat,
    /// Database file.
    #[arg(long, default_value = "strapcal.db")]
    pub db: PathBuf,
}

/// Runs `strapcal noise` on `store` (opened from `db`).
pub async fn run(store: &Store, args: &NoiseArgs, db: &Path) -> anyhow::Result<ExitCode> {
    let channels = load(store, args.run_id, db).await?;
    let text = match args.format {
        NoiseFormat::Json => serde_json::to_string_pretty(&channels)? + "\n",
        NoiseFormat::Csv => csv(&channels),
        NoiseFormat::Table => table(&channels),
    };
    print!("{text}");
    Ok(ExitCode::SUCCESS)
}

/// After `strapcal calibrate --procedure noise`: the terms of the noise runs `run_ids` (passed,
/// hence analysed) in volts and sensor units, as `strapcal noise` prints them.
pub async fn print_runs(store: &Store, run_ids: &[i64], db: &Path) -> anyhow::Result<()> {
    for &run_id in run_ids {
        let channels = load(store, run_id, db).await?;
        print!(
            "\nnoise run {run_id}, terms in volts and sensor units:\n{}",
            table(&channels)
        );
    }
    Ok(())
}

/// Noise run `run_id`'s channels with their sensor units; an error for an unknown run or
/// one without a noise analysis.
async fn load(store: &Store, run_id: i64, db: &Path) -> anyhow::Result<Vec<NoiseChannelUnits>> {
    let detail = store
        .run_detail(run_id)
        .await?
        .with_context(|| format!("no run {run_id} in {}", db.display()))?;
    let channels = store.noise(run_id).await?;
    if channels.is_empty() {
        bail!(
            "run {run_id} has no noise analysis (procedure {:?}, status {})",
            detail.run.procedure,
            detail.run.status
        );
    }
    Ok(with_sensor_units(store, &detail.run.serial, channels).await?)
}

/// The sensor-unit term of `t`'s symbol, if any.
fn sensor<'a>(c: &'a NoiseChannelUnits, t: &NoiseTermView) -> Option<&'a NoiseTermView> {
    c.sensor_terms.as_deref()?.iter().find(|s| s.term == t.term)
}

fn csv(channels: &[NoiseChannelUnits]) -> String {
    let mut out =
        String::from("channel,term,value,u,unit,significant,sensor_value,sensor_u,sensor_unit\n");
    for c in channels {
        for t in &c.channel.terms {
            let _ = write!(
                out,
                "{},{},{:e},{:e},{},{}",
                c.channel.channel, t.term, t.value, t.u, t.unit, t.significant
            );
            match sensor(c, t) {
                Some(s) => {
                    let _ = writeln!(out, ",{:e},{:e},{}", s.value, s.u, s.unit);
                }
                None => out.push_str(",,,\n"),
            }
        }
    }
    out
}

fn table(channels: &[NoiseChannelUnits]) -> String {
    let mut t = Table::new(
        "",
        &[
            "chan", "term", "value", "u", "unit", "sensor", "u", "unit", "",
        ],
    );
    for c in channels {
        for term in &c.channel.terms {
            let s = sensor(c, term);
            t.row([
                c.channel.channel.clone(),
                term.term.clone(),
                format!("{:.4e}", term.value),
                format!("{:.2e}", term.u),
                term.unit.clone(),
                s.map_or("–".into(), |s| format!("{:.4e}", s.value)),
                s.map_or(String::new(), |s| format!("{:.2e}", s.u)),
                s.map_or(String::new(), |s| s.unit.clone()),
                if term.significant { "" } else { "(n.s.)" }.into(),
            ]);
        }
    }
    let mut out = String::new();
    t.render(&mut out);
    out.push_str("\nsensor units from:\n");
    for c in channels {
        let name = &c.channel.channel;
        let _ = match (&c.sensor_scale, &c.sensor_units_reason) {
            (Some(s), _) => writeln!(
                out,
                "  {name}: {} {}, {:.6e} V/({}) (u {:.1e} relative), {} set {} (run {}), {}{}",
                s.kind.as_str(),
                s.axis,
                s.v_per_si_unit,
                s.si_unit,
                s.v_per_si_unit_u / s.v_per_si_unit,
                s.kind.as_str(),
                s.sensor_set_id,
                s.sensor_run_id,
                match (s.channel_set_id, s.channel_run_id) {
                    (Some(set), Some(run)) => format!("channel set {set} (run {run})"),
                    (Some(set), None) => format!("channel set {set}"),
                    _ => "no channel set (gain 1)".into(),
                },
                if s.stale {
                    "; stale: the current channel set is another"
                } else {
                    ""
                },
            ),
            (None, why) => writeln!(
                out,
                "  {name}: none: {}",
                why.as_deref().unwrap_or("no sensor set")
            ),
        };
    }
    out.push_str("\nIEEE 952 model fit (docs/noise.md):\n");
    for c in channels {
        let name = &c.channel.channel;
        let _ = match &c.channel.fit_check {
            None => writeln!(out, "  {name}: not checked"),
            Some(f) => writeln!(
                out,
                "  {name}: {} over {:.3}–{:.3} s (χ² {} on {} dof, p {}){}{}",
                if f.fits {
                    "fits"
                } else {
                    "DOES NOT FIT, no term significant"
                },
                f.range.from_s,
                f.range.to_s,
                f.chi2.map_or("–".into(), |c| format!("{c:.2}")),
                f.dof,
                f.p_value.map_or("–".into(), |p| format!("{p:.3}")),
                tau_ranges(" misses at ", &f.failing),
                f.whole_curve.as_ref().map_or(String::new(), |w| tau_ranges(
                    "; the whole curve does not fit, misses at ",
                    &w.failing
                )),
            ),
        };
    }
    if channels.iter().any(|c| c.channel.input == "zero") {
        out.push_str(
            "(zero input: the acquisition chain's noise referred to the sensor axis, not the \
             sensor's own)\n",
        );
    }
    out
}

/// `prefix` and the τ ranges, or nothing if there are none.
fn tau_ranges(prefix: &str, ranges: &[strapcal_procedures::allan::TauRange]) -> String {
    if ranges.is_empty() {
        return String::new();
    }
    let list: Vec<String> = ranges
        .iter()
        .map(|r| format!("{:.3}–{:.3} s", r.from_s, r.to_s))
        .collect();
    format!("{prefix}{}", list.join(", "))
}
