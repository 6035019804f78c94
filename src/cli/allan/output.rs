//! The output side of `strapcal allan` and the noise exports: the curve and term rows
//! ([`to_csv`]), `strapcal export RUN_ID --curve` and `--samples`.

use std::path::Path;

use anyhow::{Context, anyhow, bail};

use super::ColumnNoise;
use crate::storage::{NoiseRecording, Store};

/// `strapcal export RUN_ID --curve FILE`: writes noise run `run_id`'s stored curves and terms
/// in the CSV format of [`to_csv`] (Allan rows, then the terms, per channel).
pub async fn export_curve(
    store: &Store,
    run_id: i64,
    path: &Path,
    db: &Path,
) -> anyhow::Result<()> {
    let channels = store.noise(run_id).await?;
    if channels.is_empty() {
        bail!("run {run_id} in {} has no noise analysis", db.display());
    }
    let mut out = csv::Writer::from_writer(Vec::new());
    let write = |out: &mut csv::Writer<Vec<u8>>| -> csv::Result<()> {
        for c in &channels {
            let points = c
                .allan
                .iter()
                .map(|p| (p.tau_s, p.dev, p.ci_low, p.ci_high, p.n_terms));
            write_curve(out, &c.channel, points)?;
            let terms = c.terms.iter().map(|t| {
                (
                    t.term.as_str(),
                    t.value,
                    t.u,
                    t.unit.as_str(),
                    t.significant,
                )
            });
            write_terms(out, &c.channel, terms)?;
        }
        Ok(())
    };
    write(&mut out).with_context(|| format!("writing {}", path.display()))?;
    let bytes = out
        .into_inner()
        .map_err(|e| anyhow!("writing {}: {}", path.display(), e.error()))?;
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// `strapcal export RUN_ID --samples FILE`: writes noise run `run_id`'s recording from
/// `store` (the database at `db`) to `path`.
pub async fn export_samples(
    store: &Store,
    run_id: i64,
    path: &Path,
    db: &Path,
) -> anyhow::Result<std::process::ExitCode> {
    let Some(recording) = store.noise_recording(run_id).await? else {
        bail!(
            "run {run_id} in {} has no recorded samples (neither sensor segments nor a noise recording)",
            db.display()
        );
    };
    write_samples_csv(&recording, path)?;
    eprintln!(
        "strapcal: wrote {} channel(s) × {} samples at {} Hz to {}",
        recording.channels.len(),
        recording.volts.first().map_or(0, Vec::len),
        recording.rate_hz,
        path.display()
    );
    Ok(std::process::ExitCode::SUCCESS)
}

/// The CSV output: per column, the curve rows `column,tau_s,adev,ci_low,ci_high,n_terms`,
/// then the term rows `column,term,value,u,unit,significant` (RFC 4180 quoting: a column
/// name with a comma is quoted).
pub fn to_csv(columns: &[ColumnNoise]) -> String {
    let mut out = csv::Writer::from_writer(Vec::new());
    for c in columns {
        let points = c
            .noise
            .allan
            .points
            .iter()
            .map(|p| (p.tau_s, p.dev, p.ci_low, p.ci_high, p.n_terms));
        // Writing into a Vec cannot fail.
        let _ = write_curve(&mut out, &c.column, points);
        let terms = c.noise.terms.iter().flat_map(|terms| {
            terms.named().into_iter().filter_map(|(symbol, term)| {
                term.map(|t| (symbol, t.value, t.u, t.unit.as_str(), t.significant))
            })
        });
        let _ = write_terms(&mut out, &c.column, terms);
    }
    let bytes = out.into_inner().unwrap_or_default();
    String::from_utf8(bytes).unwrap_or_default()
}

/// The curve block: header row, then `column, τ, σ, low, high, n` per point.
fn write_curve<W: std::io::Write>(
    out: &mut csv::Writer<W>,
    column: &str,
    points: impl Iterator<Item = (f64, f64, f64, f64, usize)>,
) -> csv::Result<()> {
    out.write_record(["column", "tau_s", "adev", "ci_low", "ci_high", "n_terms"])?;
    for (tau_s, dev, lo, hi, n) in points {
        out.write_record([
            column,
            &format!("{tau_s:e}"),
            &format!("{dev:e}"),
            &format!("{lo:e}"),
            &format!("{hi:e}"),
            &n.to_string(),
        ])?;
    }
    Ok(())
}

/// The terms block: header row, then `column, term, value, u, unit, significant`.
fn write_terms<'a, W: std::io::Write>(
    out: &mut csv::Writer<W>,
    column: &str,
    terms: impl Iterator<Item = (&'a str, f64, f64, &'a str, bool)>,
) -> csv::Result<()> {
    out.write_record(["column", "term", "value", "u", "unit", "significant"])?;
    for (term, value, u, unit, significant) in terms {
        out.write_record([
            column,
            term,
            &format!("{value:e}"),
            &format!("{u:e}"),
            unit,
            &significant.to_string(),
        ])?;
    }
    Ok(())
}

/// Writes `recording` as CSV (header row of channel names, one row per sample, volts in
/// shortest round-trip form) to `path`.
pub fn write_samples_csv(recording: &NoiseRecording, path: &Path) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = csv::Writer::from_writer(std::io::BufWriter::new(file));
    let mut write = || -> csv::Result<()> {
        out.write_record(&recording.channels)?;
        let rows = recording.volts.iter().map(Vec::len).min().unwrap_or(0);
        let mut cell = String::new();
        for i in 0..rows {
            for column in &recording.volts {
                cell.clear();
                crate::sensor_csv::push_number(&mut cell, column[i]);
                out.write_field(&cell)?;
            }
            out.write_record(None::<&[u8]>)?;
        }
        out.flush()?;
        Ok(())
    };
    write().with_context(|| format!("writing {}", path.display()))
}
