//! `strapcal export RUN_ID --samples FILE` for a noise run: the raw recording as CSV (a
//! header row of channel names, one row per sample, volts in shortest round-trip form, what
//! `strapcal allan` reads), streamed chunk by chunk from the database, so a 24-hour
//! recording is never held in memory (one chunk per channel at a time).
//!
//! A partial recording (its run failed or aborted while recording) is written too, with a
//! warning on stderr saying so.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::process::ExitCode;

use anyhow::{Context, bail};

use crate::storage::Store;

/// Writes noise run `run_id`'s recording from `store` (the database at `db`) to `path`.
pub async fn export_samples(
    store: &Store,
    run_id: i64,
    path: &Path,
    db: &Path,
) -> anyhow::Result<ExitCode> {
    let channels = store.noise_recorded_channels(run_id).await?;
    if channels.is_empty() {
        bail!(
            "run {run_id} in {} has no recorded samples (neither sensor segments nor a noise recording)",
            db.display()
        );
    }
    let rows = channels.iter().map(|c| c.samples).min().unwrap_or(0) as usize;
    let chunks = channels.iter().map(|c| c.chunks).min().unwrap_or(0) as u64;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    let writing = || format!("writing {}", path.display());
    let names: Vec<&str> = channels.iter().map(|c| c.channel.as_str()).collect();
    writeln!(out, "{}", names.join(",")).with_context(writing)?;
    let mut line = String::new();
    let mut written = 0usize;
    for seq in 0..chunks {
        let mut block = Vec::with_capacity(channels.len());
        for c in &channels {
            block.push(store.noise_chunk(run_id, c, seq).await?);
        }
        let len = block
            .iter()
            .map(Vec::len)
            .min()
            .unwrap_or(0)
            .min(rows - written);
        for i in 0..len {
            line.clear();
            for (k, (codes, c)) in block.iter().zip(&channels).enumerate() {
                if k > 0 {
                    line.push(',');
                }
                let _ = write!(line, "{}", f64::from(codes[i]) * c.volts_per_code);
            }
            writeln!(out, "{line}").with_context(writing)?;
        }
        written += len;
    }
    out.flush().with_context(writing)?;
    let complete = channels.iter().all(|c| c.complete);
    if !complete {
        eprintln!(
            "strapcal: warning: run {run_id}'s noise recording is partial (the run ended \
             before it did; it was never analysed)"
        );
    }
    eprintln!(
        "strapcal: wrote {} channel(s) × {written} samples at {} Hz to {}",
        channels.len(),
        channels[0].rate_hz,
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}
