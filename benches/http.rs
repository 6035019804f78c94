//! HTTP benchmark (issue 11, "Performance"): the real server in-process on 127.0.0.1:0 over a
//! populated database, measured with keep-alive HTTP/1.1 clients, next to the bare SQLite
//! query set of the same lookup, in the same run.
//!
//! `cargo bench --bench http -- --db PATH` measures the database at PATH (build one with
//! `strapcal dev populate`, docs/http.md); without `--db` it populates 10³ devices into a
//! temporary directory first. Flags (or environment variables): `--seconds S`
//! (`STRAPCAL_BENCH_SECONDS`, default 3: the length of each closed-loop phase),
//! `--timeout S` (`STRAPCAL_BENCH_TIMEOUT`, default 20: the client's per-request timeout),
//! `--db PATH` (`STRAPCAL_BENCH_DB`).
//!
//! Phases, each bounded in time: `GET /api/devices/{serial}/coefficients` for random serials
//! at concurrency 1, 16 and 64; the bare query set at concurrency 1 and 16; overload (the
//! coefficient p99 at concurrency 16 alone, then while 1000 idle connections are held and 200
//! slow clients send their headers one byte every 100 ms, then a burst at concurrency 256);
//! the pages and the device list (`/`, `/?q=`, `/devices/{serial}`, `/api/devices?limit=`,
//! `/api/devices?q=`) at concurrency 1 and 16. A route whose single probe request takes more
//! than 1 s is measured only by that probe. Every status code seen is counted; 5xx counts are
//! printed prominently.

#[path = "http/load.rs"]
mod load;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use strapcal::http::{AppState, serve};
use strapcal::storage::{Store, populated_serial};
use tokio_util::sync::CancellationToken;

use load::{Outcome, Rng, Stats, closed_loop, hold_overload};

/// Devices the bench populates when no database is given.
const DEFAULT_DEVICES: u64 = 1000;

/// What the command line and the environment ask for.
struct Options {
    db: Option<PathBuf>,
    phase: Duration,
    timeout: Duration,
}

fn options() -> anyhow::Result<Options> {
    let env_secs = |name: &str, default: f64| -> anyhow::Result<f64> {
        match std::env::var(name) {
            Ok(text) => text.parse().with_context(|| format!("{name}={text}")),
            Err(_) => Ok(default),
        }
    };
    let mut options = Options {
        db: std::env::var_os("STRAPCAL_BENCH_DB").map(PathBuf::from),
        phase: Duration::from_secs_f64(env_secs("STRAPCAL_BENCH_SECONDS", 3.0)?),
        timeout: Duration::from_secs_f64(env_secs("STRAPCAL_BENCH_TIMEOUT", 20.0)?),
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().with_context(|| format!("{arg} needs a value"));
        match arg.as_str() {
            "--db" => options.db = Some(PathBuf::from(value()?)),
            "--seconds" => options.phase = Duration::from_secs_f64(value()?.parse()?),
            "--timeout" => options.timeout = Duration::from_secs_f64(value()?.parse()?),
            // `cargo bench` passes --bench (and filters); nothing to do with them.
            _ => {}
        }
    }
    Ok(options)
}

/// Populates `devices` devices into `db` with the real binary.
fn populate(db: &Path, devices: u64) -> anyhow::Result<()> {
    eprintln!(
        "http bench: no --db given: populating {devices} devices into {}",
        db.display()
    );
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_strapcal"))
        .args(["--log", "error", "dev", "populate", "--db"])
        .arg(db)
        .args([
            "--devices",
            &devices.to_string(),
            "--runs-per-device",
            "1.5",
        ])
        .stdout(std::process::Stdio::null())
        .status()
        .context("running strapcal dev populate")?;
    if !status.success() {
        bail!("strapcal dev populate failed: {status}");
    }
    Ok(())
}

/// The CPU model and core count, from /proc/cpuinfo.
fn machine() -> String {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|r| r.trim_start_matches([' ', '\t', ':']))
        })
        .unwrap_or("unknown CPU");
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load: Vec<&str> = load.split_whitespace().take(3).collect();
    format!(
        "{model}, {cores} cores available, load average {}",
        load.join(" ")
    )
}

/// The soft limit on open files, from /proc/self/limits.
fn open_file_limit() -> Option<u64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits.lines().find(|l| l.starts_with("Max open files"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

fn main() -> anyhow::Result<()> {
    let options = options()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(run(options))
}

async fn run(options: Options) -> anyhow::Result<()> {
    let _temp;
    let db = match &options.db {
        Some(db) => db.clone(),
        None => {
            let dir = tempfile::tempdir()?;
            let db = dir.path().join("bench-1e3.db");
            populate(&db, DEFAULT_DEVICES)?;
            _temp = dir;
            db
        }
    };
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    let store = Store::open(&db).await?;
    let devices = store.device_count().await?;
    let last = store.last_populated_index().await?;
    if last == 0 {
        bail!("{} has no populated devices (SIM-0000001 …)", db.display());
    }
    let size = std::fs::metadata(&db)?.len();
    println!("# strapcal HTTP benchmark");
    println!();
    println!("- machine: {}", machine());
    println!(
        "- database: {} — {devices} devices (SIM-0000001 … {}), {:.2} GB",
        db.display(),
        populated_serial(last),
        size as f64 / 1e9
    );
    println!(
        "- phases: {:.1} s closed loop each after a warm-up; client timeout {:.0} s; \
         open-file limit {}",
        options.phase.as_secs_f64(),
        options.timeout.as_secs_f64(),
        open_file_limit().map_or("unknown".into(), |n| n.to_string())
    );
    println!();

    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let address = listener.local_addr()?;
    let base = format!("http://{address}");
    let shutdown = CancellationToken::new();
    let server = tokio::spawn(serve(
        listener,
        AppState::new(store.clone()),
        shutdown.clone(),
    ));

    let phase = options.phase;
    let timeout = options.timeout;
    let coefficients = {
        let base = base.clone();
        move |rng: &mut Rng| {
            let serial = populated_serial(rng.below(last) + 1);
            format!("{base}/api/devices/{serial}/coefficients")
        }
    };
    let mut table = Table::default();

    // Warm-up: the page cache and the server's connection pool.
    let _ = closed_loop(16, Duration::from_secs(1), timeout, coefficients.clone()).await;

    let mut http_p50_c1 = None;
    for concurrency in [1, 16, 64] {
        let stats = closed_loop(concurrency, phase, timeout, coefficients.clone()).await;
        if concurrency == 1 {
            http_p50_c1 = stats.p50();
        }
        table.row(
            "GET /api/devices/{serial}/coefficients",
            concurrency,
            &stats,
        );
    }
    for rate in [1000.0, 2000.0] {
        let stats = load::open_loop(rate, 64, phase, timeout, coefficients.clone()).await;
        table.row(
            &format!("coefficients, open loop at {rate:.0} req/s"),
            64,
            &stats,
        );
    }
    let bare = load::bare_query_set(&db, phase, last).await?;
    table.row("bare SQLite query set (same lookup)", 1, &bare);
    let bare16 = load::bare_query_set_concurrent(&db, phase, last, 16).await?;
    table.row("bare SQLite query set (same lookup)", 16, &bare16);
    let ratio = match (http_p50_c1, bare.p50()) {
        (Some(h), Some(b)) => format!("{:.2}", h.as_secs_f64() / b.as_secs_f64()),
        _ => "n/a".into(),
    };

    // Overload.
    let alone = closed_loop(16, phase, timeout, coefficients.clone()).await;
    table.row("coefficients, alone (before overload)", 16, &alone);
    let (loaded, held) = hold_overload(address, 1000, 200, || {
        closed_loop(16, phase, timeout, coefficients.clone())
    })
    .await;
    table.row("coefficients, 1000 idle + 200 slow clients", 16, &loaded);
    let burst = closed_loop(256, phase, timeout, coefficients.clone()).await;
    table.row("coefficients, burst", 256, &burst);
    let overload_ratio = match (loaded.p99(), alone.p99()) {
        (Some(l), Some(a)) => format!("{:.2}", l.as_secs_f64() / a.as_secs_f64()),
        _ => "n/a".into(),
    };

    // Pages and the device list.
    let device = {
        let base = base.clone();
        move |rng: &mut Rng| format!("{base}/devices/{}", populated_serial(rng.below(last) + 1))
    };
    let fixed = |path: &str| {
        let url = format!("{base}{path}");
        move |_: &mut Rng| url.clone()
    };
    let pages = Pages {
        phase,
        timeout,
        coefficients: coefficients.clone(),
    };
    pages.rows(&mut table, "GET /", fixed("/")).await;
    pages
        .rows(
            &mut table,
            "GET /devices?q=SIM-00001 (search page)",
            fixed("/devices?q=SIM-00001"),
        )
        .await;
    pages
        .rows(&mut table, "GET /devices/{serial}", device)
        .await;
    let list = fixed("/api/devices?limit=50");
    pages
        .rows(&mut table, "GET /api/devices?limit=50", list)
        .await;
    let search = fixed("/api/devices?q=SIM-00001&limit=50");
    pages
        .rows(&mut table, "GET /api/devices?q=SIM-00001&limit=50", search)
        .await;

    table.print();
    println!();
    println!("- HTTP p50 / bare query set p50 at concurrency 1: {ratio} (goal ≤ 3)");
    println!(
        "- overload: p99 with 1000 idle + 200 slow clients / p99 alone: {overload_ratio} (goal ≤ 2)"
    );
    println!("- overload connections: {held}");
    println!(
        "- 503 + Retry-After (shed under overload): {} responses",
        table.shed()
    );
    let server_errors = table.server_errors();
    if server_errors > 0 {
        println!();
        println!(
            "**!!! {server_errors} responses with a 5xx status other than 503 (see the table) !!!**"
        );
    } else {
        println!("- no 5xx response other than 503 in any phase");
    }
    shutdown.cancel();
    let _ = tokio::time::timeout(Duration::from_secs(5), server).await;
    store.close().await;
    Ok(())
}

/// How the page routes are measured; `coefficients` is the cheap request that tells when the
/// server is idle again.
struct Pages<C> {
    phase: Duration,
    timeout: Duration,
    coefficients: C,
}

impl<C: FnMut(&mut Rng) -> String + Clone> Pages<C> {
    /// A page route: a single probe, then concurrency 1 and 16 unless the probe took over
    /// 1 s; after a probe that timed out, waits (up to 60 s) until the server answers the
    /// coefficient lookup quickly again, so the next route starts on an idle server.
    async fn rows<F>(&self, table: &mut Table, name: &str, url: F)
    where
        F: FnMut(&mut Rng) -> String + Clone + Send + 'static,
    {
        let probe = load::probe(self.timeout, url.clone()).await;
        let slow = match &probe.outcome {
            Outcome::Status(_, latency) => *latency > Duration::from_secs(1),
            Outcome::Failed(_) => true,
        };
        if slow {
            table.row(
                &format!("{name} (single probe: too slow to load)"),
                1,
                &probe.stats(),
            );
            if let Outcome::Failed(_) = probe.outcome {
                let waited = load::settle(
                    self.timeout,
                    Duration::from_secs(60),
                    self.coefficients.clone(),
                )
                .await;
                eprintln!(
                    "http bench: waited {:.1} s for the server to settle after {name}",
                    waited.as_secs_f64()
                );
            }
            return;
        }
        for concurrency in [1, 16] {
            let stats = closed_loop(concurrency, self.phase, self.timeout, url.clone()).await;
            table.row(name, concurrency, &stats);
        }
    }
}

/// The printed result table (Markdown).
#[derive(Default)]
struct Table {
    rows: Vec<(String, usize, Stats)>,
}

impl Table {
    fn row(&mut self, name: &str, concurrency: usize, stats: &Stats) {
        eprintln!("http bench: {name} at {concurrency}: {}", stats.summary());
        self.rows
            .push((name.to_owned(), concurrency, stats.clone()));
    }

    fn server_errors(&self) -> u64 {
        self.rows.iter().map(|(_, _, s)| s.server_errors()).sum()
    }

    fn shed(&self) -> u64 {
        self.rows.iter().map(|(_, _, s)| s.shed()).sum()
    }

    fn print(&self) {
        println!(
            "| what | conc. | requests | req/s | p50 ms | p99 ms | non-2xx / errors | statuses |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---|");
        for (name, concurrency, s) in &self.rows {
            let ms = |d: Option<Duration>| {
                d.map_or("—".into(), |d| format!("{:.3}", d.as_secs_f64() * 1e3))
            };
            println!(
                "| {name} | {concurrency} | {} | {:.0} | {} | {} | {} | {} |",
                s.count(),
                s.throughput(),
                ms(s.p50()),
                ms(s.p99()),
                s.not_ok(),
                s.statuses()
            );
        }
    }
}
