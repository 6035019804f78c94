//! `strapcal allan`: offline noise analysis of a recording (CSV in, Allan curve and IEEE 952
//! terms out).
//!
//! The input is a header row naming the columns and one row per sample, one numeric cell
//! per column (what `strapcal export RUN_ID --samples FILE.csv` writes), read with the `csv`
//! crate; a UTF-8 byte-order mark is skipped. The header is required: a first row of numbers
//! is refused unless `--no-header`, which names the columns by their 1-based index ("1",
//! "2", …). Duplicate or empty column names are refused, and so is a result that is not
//! finite (samples so large that the cumulative sums overflow). The file is read row by row
//! into one [`SumsBuilder`] per column, so only the cumulative sums are held.
//! [`analyze_bytes`] is the same reader over bytes, without I/O (the fuzzing entry point).

use std::io::BufRead;
use std::path::Path;

use anyhow::{Context, anyhow, bail};
use serde::Serialize;
use strapcal_procedures::allan::{ChannelNoise, SumsBuilder, analyze_sums};

use crate::csv_input::{csv_reader, error_line, skip_bom};
use crate::storage::{NoiseRecording, Store};

/// What `strapcal allan` reads: the column, the unit, the header.
#[derive(Debug, Clone, Copy)]
pub struct AllanInput<'a> {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Only this column (by name, or by 1-based index with `no_header`).
    pub column: Option<&'a str>,
    /// Unit of the samples (names the terms' units).
    pub unit: &'a str,
    /// The file has no header row: the columns are named "1", "2", ….
    pub no_header: bool,
}

/// `strapcal allan`: analyses `input` and prints CSV (or JSON if `json`).
pub fn run(
    input: &Path,
    options: &AllanInput<'_>,
    json: bool,
) -> anyhow::Result<std::process::ExitCode> {
    let columns = analyze_csv(input, options)?;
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

/// Reads `path` and analyses every column (or only `options.column`).
///
/// Errors name the file, and for a bad cell its 1-based row (the file's line; the header is
/// row 1) and column.
pub fn analyze_csv(path: &Path, options: &AllanInput<'_>) -> anyhow::Result<Vec<ColumnNoise>> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    analyze_reader(std::io::BufReader::new(file), options)
        .map_err(|e| anyhow!("{}: {e:#}", path.display()))
}

/// [`analyze_reader`] over bytes: no I/O (the fuzzing entry point of the Allan CSV).
pub fn analyze_bytes(bytes: &[u8], options: &AllanInput<'_>) -> anyhow::Result<Vec<ColumnNoise>> {
    analyze_reader(bytes, options)
}

/// Reads a recording from `reader` and analyses its columns (see the module documentation
/// for the format); errors name the row and column, not the file.
pub fn analyze_reader<R: BufRead>(
    mut reader: R,
    options: &AllanInput<'_>,
) -> anyhow::Result<Vec<ColumnNoise>> {
    let rate_hz = options.rate_hz;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("--rate must be a positive number of samples per second (got {rate_hz})");
    }
    skip_bom(&mut reader).context("reading row 1")?;
    let mut csv = csv_reader(reader);
    let mut record = csv::StringRecord::new();
    let mut row = 0;
    let mut next = |record: &mut csv::StringRecord, row: &mut usize| -> anyhow::Result<bool> {
        match csv.read_record(record) {
            Ok(more) => {
                *row = record.position().map_or(*row + 1, |p| p.line() as usize);
                Ok(more)
            }
            Err(e) => {
                let line = error_line(&e).map_or(*row + 1, |l| l as usize);
                bail!("row {line}: cannot read: {e}")
            }
        }
    };
    if !next(&mut record, &mut row)? {
        bail!("empty file (expected a header row)");
    }
    let names = column_names(&record, row, options.no_header)?;
    let wanted: Vec<usize> = match options.column {
        Some(name) => match names.iter().position(|n| n == name) {
            Some(i) => vec![i],
            None => bail!("no column {name:?} (columns: {})", names.join(", ")),
        },
        None => (0..names.len()).collect(),
    };
    let mut builders: Vec<SumsBuilder> = wanted
        .iter()
        .map(|&i| SumsBuilder::new(rate_hz, i))
        .collect::<Result<_, _>>()?;
    let mut largest = vec![0.0_f64; wanted.len()];
    let mut data = options.no_header;
    loop {
        if data {
            if record.len() == 1 && record[0].is_empty() {
                // A line of blanks.
            } else if record.len() != names.len() {
                bail!(
                    "row {row} has {} cells, the header has {}",
                    record.len(),
                    names.len()
                );
            } else {
                for ((builder, &col), big) in builders.iter_mut().zip(&wanted).zip(&mut largest) {
                    let cell = &record[col];
                    let value: f64 = cell
                        .parse()
                        .ok()
                        .filter(|v: &f64| v.is_finite())
                        .with_context(|| {
                            format!(
                                "row {row}, column {:?}: {cell:?} is not a finite number",
                                names[col]
                            )
                        })?;
                    *big = big.max(value.abs());
                    builder.push(value)?;
                }
            }
        }
        data = true;
        if !next(&mut record, &mut row)? {
            break;
        }
    }
    builders
        .into_iter()
        .zip(&wanted)
        .zip(largest)
        .map(|((builder, &col), big)| {
            let n = builder.len();
            let sums = builder.finish().map_err(|_| {
                anyhow!("column {:?} has {n} sample(s), need at least 2", names[col])
            })?;
            let noise = analyze_sums(&sums, options.unit, CONFIDENCE);
            if !finite(&noise) {
                bail!(
                    "column {:?}: the Allan analysis is not finite (samples up to |x| = {big:e} \
                     overflow its sums): rescale the samples (and --unit)",
                    names[col]
                );
            }
            Ok(ColumnNoise {
                column: names[col].clone(),
                rate_hz,
                noise,
            })
        })
        .collect()
}

/// The column names of the first row `record`: the header (checked: no empty or duplicate
/// name, not all numbers), or with `no_header` "1", "2", ….
fn column_names(
    record: &csv::StringRecord,
    row: usize,
    no_header: bool,
) -> anyhow::Result<Vec<String>> {
    if no_header {
        return Ok((1..=record.len()).map(|i| i.to_string()).collect());
    }
    let names: Vec<String> = record.iter().map(str::to_owned).collect();
    if names.iter().all(|n| n.parse::<f64>().is_ok()) {
        bail!(
            "row {row} is not a header: every cell is a number ({}); add a header row naming \
             the columns, or pass --no-header (columns are then named 1, 2, …)",
            names.join(",")
        );
    }
    if let Some(i) = names.iter().position(String::is_empty) {
        bail!("row {row} (header): column {} has an empty name", i + 1);
    }
    for (j, name) in names.iter().enumerate() {
        if let Some(i) = names[..j].iter().position(|n| n == name) {
            bail!(
                "row {row} (header): duplicate column name {name:?} (columns {} and {})",
                i + 1,
                j + 1
            );
        }
    }
    Ok(names)
}

/// Every deviation, interval and term of `noise` is finite.
fn finite(noise: &ChannelNoise) -> bool {
    let curve = |c: &strapcal_procedures::allan::AllanCurve| {
        c.points
            .iter()
            .all(|p| p.dev.is_finite() && p.ci_low.is_finite() && p.ci_high.is_finite())
    };
    let terms = noise.terms.as_ref().is_none_or(|t| {
        t.named()
            .into_iter()
            .flat_map(|(_, term)| term)
            .all(|t| t.value.is_finite() && t.u.is_finite())
    });
    curve(&noise.allan) && curve(&noise.hadamard) && terms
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
