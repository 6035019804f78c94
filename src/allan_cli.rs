//! `strapcal allan`: offline noise analysis of a recording (CSV in, Allan curve and IEEE 952
//! terms out).
//!
//! The input is a header row naming the columns and one row per sample, one numeric cell
//! per column (what `strapcal export RUN_ID --samples FILE.csv` writes). The file is read
//! row by row into one [`SumsBuilder`] per column, so only the cumulative sums are held.

use std::fmt::Write as _;
use std::io::BufRead;
use std::path::Path;

use anyhow::{Context, bail};
use serde::Serialize;
use strapcal_procedures::allan::{ChannelNoise, SumsBuilder, analyze_sums};

use crate::storage::{NoiseRecording, Store};

/// `strapcal allan`: analyses `input` and prints CSV (or JSON if `json`).
pub fn run(
    input: &Path,
    rate_hz: f64,
    column: Option<&str>,
    unit: &str,
    json: bool,
) -> anyhow::Result<std::process::ExitCode> {
    let columns = analyze_csv(input, rate_hz, column, unit)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&columns)?);
    } else {
        print!("{}", to_csv(&columns));
    }
    Ok(std::process::ExitCode::SUCCESS)
}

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
    let mut out = String::new();
    for c in &channels {
        out.push_str("column,tau_s,adev,ci_low,ci_high,n_terms\n");
        for p in &c.allan {
            let _ = writeln!(
                out,
                "{},{:e},{:e},{:e},{:e},{}",
                c.channel, p.tau_s, p.dev, p.ci_low, p.ci_high, p.n_terms
            );
        }
        out.push_str("column,term,value,u,unit,significant\n");
        for t in &c.terms {
            let _ = writeln!(
                out,
                "{},{},{:e},{:e},{},{}",
                c.channel, t.term, t.value, t.u, t.unit, t.significant
            );
        }
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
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

/// Confidence level of the printed intervals.
pub const CONFIDENCE: f64 = 0.95;

/// The analysis of one column.
#[derive(Debug, Clone, Serialize)]
pub struct ColumnNoise {
    /// Column name from the header.
    pub column: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Curves and terms.
    #[serde(flatten)]
    pub noise: ChannelNoise,
}

/// Reads `path` and analyses every column (or only `column`) at `rate_hz`; the samples are
/// in `unit` (which names the terms' units).
///
/// Errors name the file, and for a bad cell its 1-based row (the header is row 1) and column.
pub fn analyze_csv(
    path: &Path,
    rate_hz: f64,
    column: Option<&str>,
    unit: &str,
) -> anyhow::Result<Vec<ColumnNoise>> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("--rate must be a positive number of samples per second (got {rate_hz})");
    }
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let header = match lines.next() {
        Some(line) => line.with_context(|| format!("reading {}", path.display()))?,
        None => bail!("{}: empty file (expected a header row)", path.display()),
    };
    let names: Vec<String> = header.split(',').map(|c| c.trim().to_owned()).collect();
    if names.iter().any(String::is_empty) {
        bail!(
            "{}: row 1 (header) has an empty column name",
            path.display()
        );
    }
    let wanted: Vec<usize> = match column {
        Some(name) => match names.iter().position(|n| n == name) {
            Some(i) => vec![i],
            None => bail!(
                "{}: no column {name:?} (columns: {})",
                path.display(),
                names.join(", ")
            ),
        },
        None => (0..names.len()).collect(),
    };
    let mut builders: Vec<SumsBuilder> = wanted
        .iter()
        .map(|&i| SumsBuilder::new(rate_hz, i))
        .collect::<Result<_, _>>()?;
    for (index, line) in lines.enumerate() {
        let row = index + 2;
        let line = line.with_context(|| format!("reading {} row {row}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != names.len() {
            bail!(
                "{}: row {row} has {} cells, the header has {}",
                path.display(),
                cells.len(),
                names.len()
            );
        }
        for (builder, &col) in builders.iter_mut().zip(&wanted) {
            let cell = cells[col].trim();
            let value: f64 = cell
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .with_context(|| {
                    format!(
                        "{}: row {row}, column {:?}: {cell:?} is not a finite number",
                        path.display(),
                        names[col]
                    )
                })?;
            builder.push(value)?;
        }
    }
    builders
        .into_iter()
        .zip(&wanted)
        .map(|(builder, &col)| {
            let n = builder.len();
            let sums = builder.finish().map_err(|_| {
                anyhow::anyhow!(
                    "{}: column {:?} has {n} sample(s), need at least 2",
                    path.display(),
                    names[col]
                )
            })?;
            Ok(ColumnNoise {
                column: names[col].clone(),
                rate_hz,
                noise: analyze_sums(&sums, unit, CONFIDENCE),
            })
        })
        .collect()
}

/// The CSV output: per column, the curve rows `column,tau_s,adev,ci_low,ci_high,n_terms`,
/// then the term rows `column,term,value,u,unit,significant`.
pub fn to_csv(columns: &[ColumnNoise]) -> String {
    let mut out = String::new();
    for c in columns {
        out.push_str("column,tau_s,adev,ci_low,ci_high,n_terms\n");
        for p in &c.noise.allan.points {
            let _ = writeln!(
                out,
                "{},{:e},{:e},{:e},{:e},{}",
                c.column, p.tau_s, p.dev, p.ci_low, p.ci_high, p.n_terms
            );
        }
        out.push_str("column,term,value,u,unit,significant\n");
        if let Some(terms) = &c.noise.terms {
            for (symbol, term) in terms.named() {
                if let Some(t) = term {
                    let _ = writeln!(
                        out,
                        "{},{symbol},{:e},{:e},{},{}",
                        c.column, t.value, t.u, t.unit, t.significant
                    );
                }
            }
        }
    }
    out
}

/// Writes `recording` as CSV (header row of channel names, one row per sample, volts in
/// shortest round-trip form) to `path`.
pub fn write_samples_csv(recording: &NoiseRecording, path: &Path) -> anyhow::Result<()> {
    use std::io::Write as _;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    let write = |out: &mut std::io::BufWriter<std::fs::File>| -> std::io::Result<()> {
        writeln!(out, "{}", recording.channels.join(","))?;
        let rows = recording.volts.iter().map(Vec::len).min().unwrap_or(0);
        let mut line = String::new();
        for i in 0..rows {
            line.clear();
            for (c, column) in recording.volts.iter().enumerate() {
                if c > 0 {
                    line.push(',');
                }
                let _ = write!(line, "{}", column[i]);
            }
            writeln!(out, "{line}")?;
        }
        out.flush()
    };
    write(&mut out).with_context(|| format!("writing {}", path.display()))
}
