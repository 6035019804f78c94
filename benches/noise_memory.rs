//! Noise-recording memory benchmark: the `noise` procedure on the simulated block (direct
//! transport, `SimBoard`, a real SQLite file in a temporary directory) for simulated
//! recordings of several hours, each in its own child process so its peak resident set
//! (`VmHWM` of `/proc/self/status`) is its own.
//!
//! Run with `cargo bench --bench noise_memory -- [--hours 1,6,24] [--channels ax]`.
//! `--channels` is a comma-separated list of channel names (default: the six sensor
//! channels). Prints per duration the samples per channel, wall time, peak RSS and the
//! database size; peak RSS should not grow with the duration.

use std::process::{Command, ExitCode};
use std::time::Instant;

use strapcal::config::Config;
use strapcal::selector::MockTransport;
use strapcal::station::boards::open_mock;
use strapcal::station::{NoProgress, Procedure, RunContext, calibrate};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::mock::{BlockSpec, Pacing};

const RATE_HZ: u32 = 1000;

/// `VmHWM` (peak resident set) of this process, KiB.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn flag<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// One recording of `hours` on `channels`, in this process; prints one result line.
fn child(hours: f64, channels: &str) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let dir = tempfile::tempdir()?;
        let db = dir.path().join("strapcal.db");
        let store = Store::open(&db).await?;
        let mut station = strapcal::config::StationConfig::default();
        station.noise.duration_s = hours * 3600.0;
        station.noise.sample_rate_hz = RATE_HZ;
        station.channels.channels = channels.split(',').map(str::to_owned).collect();
        let config = Config::from_station(station)?;
        let spec = BlockSpec::random(7, SerialNumber::parse("BENCH-1")?);
        let mut opened = open_mock(spec, MockTransport::Direct, &config, Pacing::Simulated).await?;
        let run = RunContext {
            procedure: Procedure::Noise,
            ..RunContext::default()
        };
        let start = Instant::now();
        let report = calibrate(opened.board.as_mut(), &config, &store, &run, &NoProgress).await?;
        let wall_s = start.elapsed().as_secs_f64();
        anyhow::ensure!(
            report.status == RunStatus::Passed,
            "the noise run did not pass: {:?}",
            report.reason
        );
        let samples = store
            .noise(report.run_id.unwrap_or_default())
            .await?
            .first()
            .map_or(0, |c| c.samples);
        store.close().await;
        let db_mib = std::fs::metadata(&db)?.len() as f64 / 1048576.0;
        let peak_mib = peak_rss_kib().unwrap_or(0) as f64 / 1024.0;
        println!(
            "{hours:>6} h  {:>2} ch  {samples:>11} samples/ch  wall {wall_s:>8.1} s  \
             peak RSS {peak_mib:>7.1} MiB  database {db_mib:>8.1} MiB",
            report.channel_names.len()
        );
        Ok(())
    })
}

fn main() -> anyhow::Result<ExitCode> {
    let args: Vec<String> = std::env::args().collect();
    let channels = flag(&args, "--channels").unwrap_or("ax,ay,az,gx,gy,gz");
    if let Some(hours) = flag(&args, "--child") {
        child(hours.parse()?, channels)?;
        return Ok(ExitCode::SUCCESS);
    }
    let hours: Vec<f64> = flag(&args, "--hours")
        .unwrap_or("1,6,24")
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    println!("noise procedure at {RATE_HZ} Hz on the simulated block, channels {channels}");
    let me = std::env::current_exe()?;
    for h in hours {
        let status = Command::new(&me)
            .args(["--child", &h.to_string(), "--channels", channels])
            .status()?;
        if !status.success() {
            eprintln!("the {h} h recording failed: {status}");
            return Ok(ExitCode::FAILURE);
        }
    }
    Ok(ExitCode::SUCCESS)
}
