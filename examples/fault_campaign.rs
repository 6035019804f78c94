//! The fault campaign of issue #9 (results in `docs/reliability.md`, "Fault campaign").
//!
//! ```text
//! cargo build --bin strapcal && cargo run --example fault_campaign -- \
//!     --seed 1 --disconnects 100 --kills 50 --frames 1000000
//! ```
//!
//! Three parts, each skipped with a count of 0: disconnects at random points across
//! transports and procedures; kill -9 of the real `strapcal` binary at random points; SAMPLES
//! frames with 1 % byte corruption through the host decoder. Prints the seed and a summary
//! table per part; exits 1 when a check fails, 2 when the campaign itself could not run.

#[path = "fault_campaign/mod.rs"]
mod campaign;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

use campaign::{corruption, disconnects, kills};

/// Fault campaign: disconnects, kill -9, line corruption.
#[derive(Debug, Parser)]
struct Args {
    /// Seed of every random choice (default: from the clock, printed).
    #[arg(long)]
    seed: Option<u64>,
    /// Runs with an injected disconnect.
    #[arg(long, default_value_t = 100)]
    disconnects: usize,
    /// Calibrating processes killed with SIGKILL.
    #[arg(long, default_value_t = 50)]
    kills: usize,
    /// SAMPLES frames sent through the corrupting line.
    #[arg(long, default_value_t = 1_000_000)]
    frames: u64,
    /// Probability that a byte on the line is replaced by another value.
    #[arg(long, default_value_t = 0.01)]
    byte_error_rate: f64,
    /// Corruption part: a bare host decoder (CRC and layout only), without the station's
    /// sample-shape check (width and ADC code range).
    #[arg(long)]
    bare_decoder: bool,
    /// The strapcal binary to kill (default: `strapcal` next to this example's directory,
    /// i.e. the binary of the same profile).
    #[arg(long)]
    strapcal: Option<PathBuf>,
    /// Keep the databases in this directory (default: a temporary directory, removed).
    #[arg(long)]
    keep: Option<PathBuf>,
}

fn default_strapcal() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    // target/<profile>/examples/fault_campaign → target/<profile>/strapcal
    let dir = exe
        .parent()
        .and_then(|examples| examples.parent())
        .ok_or_else(|| anyhow::anyhow!("cannot place {}", exe.display()))?;
    Ok(dir.join("strapcal"))
}

async fn run(args: Args) -> anyhow::Result<bool> {
    let seed = args.seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs())
    });
    println!("fault campaign, seed {seed}");
    let temp = tempfile::tempdir()?;
    let dir = match &args.keep {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            dir.clone()
        }
        None => temp.path().to_owned(),
    };
    let mut reports = Vec::new();
    if args.disconnects > 0 {
        let options = disconnects::DisconnectOptions {
            runs: args.disconnects,
            seed,
            transports: disconnects::TRANSPORTS.to_vec(),
        };
        let started = std::time::Instant::now();
        let mut report = disconnects::run(&options, &dir.join("disconnects.db")).await?;
        report.figure(
            "wall time",
            format!("{:.1} s", started.elapsed().as_secs_f64()),
        );
        println!("{report}");
        reports.push(report);
    }
    if args.kills > 0 {
        let strapcal = match args.strapcal {
            Some(path) => path,
            None => default_strapcal()?,
        };
        let options = kills::KillOptions {
            kills: args.kills,
            seed,
            strapcal,
        };
        let started = std::time::Instant::now();
        let mut report = kills::run(&options, &dir.join("kills")).await?;
        report.figure(
            "wall time",
            format!("{:.1} s", started.elapsed().as_secs_f64()),
        );
        println!("{report}");
        reports.push(report);
    }
    if args.frames > 0 {
        let options = corruption::CorruptionOptions {
            frames: args.frames,
            byte_error_rate: args.byte_error_rate,
            bare_decoder: args.bare_decoder,
            seed,
        };
        let started = std::time::Instant::now();
        let mut report = corruption::run(&options)?;
        report.figure(
            "wall time",
            format!("{:.1} s", started.elapsed().as_secs_f64()),
        );
        println!("{report}");
        reports.push(report);
    }
    let failed: Vec<_> = reports.iter().filter(|r| !r.passed()).collect();
    println!("## summary (seed {seed})");
    for r in &reports {
        println!(
            "  {:<4}  {}",
            if r.passed() { "ok" } else { "FAIL" },
            r.title
        );
    }
    Ok(failed.is_empty())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    match run(args).await {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!(
                "fault campaign could not run: {e:#} (--keep DIR keeps the databases and logs)"
            );
            ExitCode::from(2)
        }
    }
}
