//! `strapcal allan`: offline noise analysis of a recording (CSV in, Allan curve and IEEE 952
//! terms out).
//!
//! The input is a header row naming the columns and one row per sample, one numeric cell
//! per column (what `strapcal export RUN_ID --samples FILE.csv` writes), read with the `csv`
//! crate; a UTF-8 byte-order mark is skipped. The header is required: a first row of numbers
//! is refused unless `--no-header`, which names the columns by their 1-based index ("1",
//! "2", …). Duplicate or empty column names are refused, and so is a result that is not
//! finite (samples so large that the cumulative sums overflow). Only the requested columns
//! are parsed, straight into one [`SumsBuilder`](strapcal_procedures::allan::SumsBuilder)
//! per column, so only their cumulative sums are held (8 bytes per sample), and a large
//! file is read by two threads ([`reader`]). [`analyze_bytes`] is the same reader over
//! bytes, without I/O (the fuzzing entry point).
//!
//! With the environment variable `STRAPCAL_TIMINGS` set (not empty), the phases' times go
//! to stderr as one line `strapcal allan timings: parse=… append=… grid=… fit=… output=…
//! total=… threads=… peak_rss_kib=…` (seconds; the peak resident set last): `parse` reads
//! the rows into the sums (including the header and `append`, the second half's samples
//! appended to the sums), `grid` the sums of squares of both deviations on the octave grid,
//! `fit` the curves (EDF, noise type, intervals) and the IEEE 952 terms, `output` the
//! printing (`benches/allan_vs_allantools.rs` reads it).

mod output;
pub mod reader;

use std::io::BufRead;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use rayon::prelude::*;
use serde::Serialize;
use strapcal_procedures::allan::{ChannelNoise, analyze_sums};

pub use output::{export_curve, export_samples, to_csv, write_samples_csv};
use reader::{Columns, Layout};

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
    let started = Instant::now();
    let mut timings = Timings::default();
    let columns = analyze_csv_timed(input, options, &mut timings)?;
    let printing = Instant::now();
    {
        use std::io::Write;
        let text = if json {
            serde_json::to_string_pretty(&columns)? + "\n"
        } else {
            to_csv(&columns)
        };
        let mut stdout = std::io::stdout().lock();
        stdout.write_all(text.as_bytes())?;
        stdout.flush()?;
    }
    timings.output = printing.elapsed();
    if std::env::var_os("STRAPCAL_TIMINGS").is_some_and(|v| !v.is_empty()) {
        let s = |d: Duration| d.as_secs_f64();
        eprintln!(
            "strapcal allan timings: parse={:.4} append={:.4} grid={:.4} fit={:.4} \
             output={:.4} total={:.4} threads={} peak_rss_kib={}",
            s(timings.parse),
            s(timings.append),
            s(timings.grid),
            s(timings.fit),
            s(timings.output),
            s(started.elapsed()),
            timings.threads,
            peak_rss_kib().unwrap_or(0)
        );
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// `VmHWM` (peak resident set) of this process, KiB, where /proc has it.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Where `strapcal allan`'s time went (see the module documentation).
#[derive(Debug, Default, Clone, Copy)]
struct Timings {
    parse: Duration,
    append: Duration,
    grid: Duration,
    fit: Duration,
    output: Duration,
    threads: usize,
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
    analyze_csv_timed(path, options, &mut Timings::default())
}

fn analyze_csv_timed(
    path: &Path,
    options: &AllanInput<'_>,
    timings: &mut Timings,
) -> anyhow::Result<Vec<ColumnNoise>> {
    let on_file = |e: anyhow::Error| anyhow!("{}: {e:#}", path.display());
    check_rate(options.rate_hz).map_err(on_file)?;
    let started = Instant::now();
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let (layout, columns) = reader::read_file(path, file, options).map_err(on_file)?;
    timings.parse = started.elapsed();
    analyze_columns(&layout, columns, options, timings).map_err(on_file)
}

/// [`analyze_reader`] over bytes: no I/O (the fuzzing entry point of the Allan CSV).
pub fn analyze_bytes(bytes: &[u8], options: &AllanInput<'_>) -> anyhow::Result<Vec<ColumnNoise>> {
    analyze_reader(bytes, options)
}

/// Reads a recording from `reader` (on one thread) and analyses its columns (see the module
/// documentation for the format); errors name the row and column, not the file.
pub fn analyze_reader<R: BufRead>(
    reader: R,
    options: &AllanInput<'_>,
) -> anyhow::Result<Vec<ColumnNoise>> {
    check_rate(options.rate_hz)?;
    let (layout, columns) = reader::read_reader(reader, options)?;
    analyze_columns(&layout, columns, options, &mut Timings::default())
}

/// The sample rate is finite and positive.
fn check_rate(rate_hz: f64) -> anyhow::Result<()> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("--rate must be a positive number of samples per second (got {rate_hz})");
    }
    Ok(())
}

/// The curves and terms of every column read.
fn analyze_columns(
    layout: &Layout,
    columns: Columns,
    options: &AllanInput<'_>,
    timings: &mut Timings,
) -> anyhow::Result<Vec<ColumnNoise>> {
    timings.append = columns.append;
    timings.threads = columns.threads;
    let sums = columns
        .builders
        .into_iter()
        .zip(&layout.wanted)
        .map(|(builder, &col)| {
            let n = builder.len();
            builder.finish().map_err(|_| {
                anyhow!(
                    "column {:?} has {n} sample(s), need at least 2",
                    layout.names[col]
                )
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let started = Instant::now();
    // Each column's grid is itself spread over all cores.
    for s in &sums {
        s.compute_octave_grid();
    }
    timings.grid = started.elapsed();
    let started = Instant::now();
    let noise: Vec<ChannelNoise> = sums
        .par_iter()
        .map(|s| analyze_sums(s, options.unit, CONFIDENCE))
        .collect();
    timings.fit = started.elapsed();
    noise
        .into_iter()
        .zip(&layout.wanted)
        .zip(columns.largest)
        .map(|((noise, &col), big)| {
            if !finite(&noise) {
                bail!(
                    "column {:?}: the Allan analysis is not finite (samples up to |x| = {big:e} \
                     overflow its sums): rescale the samples (and --unit)",
                    layout.names[col]
                );
            }
            Ok(ColumnNoise {
                column: layout.names[col].clone(),
                rate_hz: options.rate_hz,
                noise,
            })
        })
        .collect()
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
