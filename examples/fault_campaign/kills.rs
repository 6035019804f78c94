//! Part 2: kill -9 of a calibrating `strapcal` process at random points.
//!
//! Every kill spawns the real binary (`strapcal calibrate --mock`, procedure and transport
//! drawn from the seed) on one SQLite file, waits for its `running` row, then sleeps a time
//! uniform in the run's remaining span — measured beforehand by one clean timing run per
//! (procedure, transport), which also leaves a passed set current for that serial — and
//! sends SIGKILL (a signal due after the run ended is drawn again, so `kills` runs are killed
//! mid-run). The next station start on the same file is the next kill's process; after
//! the last kill, `strapcal history` and then `strapcal serve` (asked once over HTTP, then
//! stopped with SIGTERM). Measured: every killed run's status after the next start and after
//! the final `serve`, and the audit (integrity, foreign keys, no set from a killed run).

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use sqlx::sqlite::SqlitePool;

use super::{CAMPAIGN_CONFIG_TOML, PartReport, audit, item_seed};

/// Options of the kill part.
#[derive(Debug, Clone)]
pub struct KillOptions {
    /// Processes killed.
    pub kills: usize,
    /// Seed of every choice.
    pub seed: u64,
    /// The strapcal binary.
    pub strapcal: PathBuf,
}

/// The procedures and transports drawn (`--procedure`, `--mock-transport`).
const PROCEDURES: [&str; 3] = ["channels", "noise", "full"];
const TRANSPORTS: [&str; 5] = ["pty", "in-process", "direct", "can-sim", "can-slcan"];

/// How long a `running` row or a process exit is waited for at most.
const PATIENCE: Duration = Duration::from_secs(60);
/// Poll period of the database and of the child.
const POLL: Duration = Duration::from_millis(1);

/// One kind of run: what it runs on, and its measured span.
#[derive(Debug, Clone)]
struct Plan {
    procedure: &'static str,
    transport: &'static str,
    serial: String,
    /// From its `running` row appearing to the process exiting, in the timing run.
    span: Duration,
}

/// The station files of the part.
struct Station {
    strapcal: PathBuf,
    db: PathBuf,
    config: PathBuf,
    logs: PathBuf,
}

impl Station {
    fn calibrate(&self, plan: &Plan, tag: &str) -> anyhow::Result<Child> {
        let log = std::fs::File::create(self.logs.join(format!("{tag}.stderr")))?;
        Command::new(&self.strapcal)
            .args([
                "calibrate",
                "--mock",
                "--quiet",
                "--operator",
                "fault-campaign",
            ])
            .args([
                "--procedure",
                plan.procedure,
                "--mock-transport",
                plan.transport,
            ])
            .args(["--serial", &plan.serial])
            .arg("--db")
            .arg(&self.db)
            .arg("--config")
            .arg(&self.config)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .with_context(|| format!("spawning {}", self.strapcal.display()))
    }
}

async fn max_run_id(pool: &SqlitePool) -> anyhow::Result<i64> {
    let (id,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(id), 0) FROM runs")
        .fetch_one(pool)
        .await?;
    Ok(id)
}

/// Waits for the `running` row of `serial` newer than `after`; `None` if the child exited
/// first (its exit status is then in `exited`).
async fn wait_running(
    pool: &SqlitePool,
    child: &mut Child,
    serial: &str,
    after: i64,
) -> anyhow::Result<Option<i64>> {
    let started = Instant::now();
    while started.elapsed() < PATIENCE {
        let row: Option<(i64,)> = sqlx::query_as(
            "SELECT id FROM runs WHERE serial = ? AND id > ? AND status = 'running' ORDER BY id DESC LIMIT 1",
        )
        .bind(serial)
        .bind(after)
        .fetch_optional(pool)
        .await?;
        if let Some((id,)) = row {
            return Ok(Some(id));
        }
        if child.try_wait()?.is_some() {
            return Ok(None);
        }
        tokio::time::sleep(POLL).await;
    }
    anyhow::bail!("no running row for {serial} within {PATIENCE:?}")
}

async fn wait_exit(child: &mut Child) -> anyhow::Result<std::process::ExitStatus> {
    let started = Instant::now();
    while started.elapsed() < PATIENCE {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        tokio::time::sleep(POLL).await;
    }
    child.kill()?;
    anyhow::bail!("process {} did not exit within {PATIENCE:?}", child.id())
}

/// Measures `plan`'s span with one clean run; `Err` with the stored reason when the run did
/// not pass (a finding, not a campaign failure: the caller tries again and reports it).
async fn time_plan(
    station: &Station,
    plan: &mut Plan,
    pool: &SqlitePool,
    tag: &str,
) -> anyhow::Result<Result<(), String>> {
    let after = max_run_id(pool).await?;
    let mut child = station.calibrate(plan, tag)?;
    let running = wait_running(pool, &mut child, &plan.serial, after).await?;
    let seen = Instant::now();
    let status = wait_exit(&mut child).await?;
    plan.span = seen.elapsed();
    if status.success() && running.is_some() {
        return Ok(Ok(()));
    }
    let stored = match running {
        Some(id) => match audit::run_status(pool, id).await? {
            Some((status, reason)) => format!("run {id} {status}: {}", reason.unwrap_or_default()),
            None => format!("run {id} missing"),
        },
        None => "no run stored".to_owned(),
    };
    Ok(Err(format!(
        "{} / {} ({status}): {stored}",
        plan.procedure, plan.transport
    )))
}

/// Timing runs tried per plan before the part gives up.
const TIMING_ATTEMPTS: usize = 3;

/// The plan of `PROCEDURES[key.0]` on `TRANSPORTS[key.1]`, timed by a clean run (tried up
/// to [`TIMING_ATTEMPTS`] times; failed attempts are appended to `failures`).
async fn timed_plan(
    station: &Station,
    pool: &SqlitePool,
    key: (usize, usize),
    failures: &mut Vec<String>,
) -> anyhow::Result<Plan> {
    let mut plan = Plan {
        procedure: PROCEDURES[key.0],
        transport: TRANSPORTS[key.1],
        serial: format!("KL-{}-{}", PROCEDURES[key.0], TRANSPORTS[key.1]),
        span: Duration::ZERO,
    };
    for attempt in 0..TIMING_ATTEMPTS {
        let tag = format!("timing-{}-{attempt}", plan.serial);
        match time_plan(station, &mut plan, pool, &tag).await? {
            Ok(()) => return Ok(plan),
            Err(failure) => failures.push(failure),
        }
    }
    anyhow::bail!(
        "{TIMING_ATTEMPTS} clean timing runs failed: {}",
        failures.join("; ")
    )
}

/// One kill.
#[derive(Debug)]
struct Kill {
    run_id: i64,
    plan: String,
    /// The run had already ended when the signal was due.
    finished_first: bool,
    /// Status right after the kill.
    status_at_kill: String,
    /// Status after the next station start ended.
    status_after_next: Option<String>,
}

async fn status_of(pool: &SqlitePool, run_id: i64) -> anyhow::Result<String> {
    Ok(audit::run_status(pool, run_id)
        .await?
        .map_or_else(|| "missing".to_owned(), |(s, _)| s))
}

/// Starts `strapcal serve` on a free loopback port, asks `GET /api/devices` once it listens,
/// and stops it with SIGTERM. Returns what happened, for the report.
async fn serve_once(station: &Station) -> anyhow::Result<(bool, String)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let log = std::fs::File::create(station.logs.join("serve.stderr"))?;
    let mut child = Command::new(&station.strapcal)
        .arg("serve")
        .arg("--db")
        .arg(&station.db)
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()?;
    let started = Instant::now();
    let mut answered = None;
    while started.elapsed() < PATIENCE && answered.is_none() {
        if child.try_wait()?.is_some() {
            break;
        }
        answered = http_status(port, "/api/devices").ok();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // SIGTERM (std only sends SIGKILL): through kill(1).
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let exit = wait_exit(&mut child).await;
    // The check is that the station starts and serves; how it ends on SIGTERM is reported.
    let ok = answered.as_deref() == Some("200");
    Ok((
        ok,
        format!(
            "GET /api/devices → {}, after SIGTERM: {}",
            answered.as_deref().unwrap_or("no answer"),
            match exit {
                Ok(s) => s.to_string(),
                Err(e) => e.to_string(),
            }
        ),
    ))
}

/// The status code of `GET path` on loopback `port` (HTTP/1.1, connection closed).
fn http_status(port: u16, path: &str) -> anyhow::Result<String> {
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", port))?;
    stream.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )?;
    let mut answer = String::new();
    stream.read_to_string(&mut answer)?;
    answer
        .split_whitespace()
        .nth(1)
        .map(str::to_owned)
        .context("empty HTTP answer")
}

fn tally<'a>(statuses: impl Iterator<Item = &'a str>) -> String {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for s in statuses {
        *counts.entry(s).or_default() += 1;
    }
    let parts: Vec<String> = counts.iter().map(|(s, n)| format!("{s} {n}")).collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

/// Runs the part in `dir`.
pub async fn run(options: &KillOptions, dir: &Path) -> anyhow::Result<PartReport> {
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs)?;
    let station = Station {
        strapcal: options.strapcal.clone(),
        db: dir.join("station.db"),
        config: dir.join("campaign.toml"),
        logs,
    };
    anyhow::ensure!(
        station.strapcal.is_file(),
        "no strapcal binary at {} (cargo build --bin strapcal, or --strapcal PATH)",
        station.strapcal.display()
    );
    std::fs::write(&station.config, CAMPAIGN_CONFIG_TOML)?;
    let mut report = PartReport::new(format!(
        "kill -9: {} kills, seed {}, binary {}",
        options.kills,
        options.seed,
        station.strapcal.display()
    ));
    // The store creates and migrates the file; the audit connection then only reads.
    strapcal::storage::Store::open(&station.db)
        .await?
        .close()
        .await;
    let pool = audit::connect(&station.db).await?;

    let mut plans: BTreeMap<(usize, usize), Plan> = BTreeMap::new();
    let mut kills: Vec<Kill> = Vec::new();
    let mut timing_failures: Vec<String> = Vec::new();
    let mut unseen = 0usize;
    // A signal due after the run ended kills nothing: draw again until `kills` runs were
    // killed mid-run (at most 4 × as many attempts).
    let mut i = 0usize;
    while kills
        .iter()
        .filter(|k| k.status_at_kill == "running")
        .count()
        < options.kills
    {
        anyhow::ensure!(
            i < 4 * options.kills + 10,
            "{i} attempts for {} mid-run kills: the runs end before the signals",
            options.kills
        );
        let mut rng = StdRng::seed_from_u64(item_seed(options.seed, 2, i as u64));
        let key = (
            rng.random_range(0..PROCEDURES.len()),
            rng.random_range(0..TRANSPORTS.len()),
        );
        if let std::collections::btree_map::Entry::Vacant(slot) = plans.entry(key) {
            let plan = timed_plan(&station, &pool, key, &mut timing_failures).await?;
            slot.insert(plan);
        }
        let plan = &plans[&key];
        let after = max_run_id(&pool).await?;
        let mut child = station.calibrate(plan, &format!("kill-{i:03}"))?;
        let running = wait_running(&pool, &mut child, &plan.serial, after).await?;
        // This process is the next station start after the previous kill.
        let Some(run_id) = running else {
            // It ran and ended between two polls: nothing to kill; draw again.
            unseen += 1;
            i += 1;
            continue;
        };
        let delay = plan.span.mul_f64(rng.random_range(0.0..1.0));
        tokio::time::sleep(delay).await;
        let finished_first = child.try_wait()?.is_some();
        if !finished_first {
            child.kill().context("SIGKILL")?;
        }
        let _ = wait_exit(&mut child).await?;
        if let Some(previous) = kills.last_mut() {
            previous.status_after_next = Some(status_of(&pool, previous.run_id).await?);
        }
        kills.push(Kill {
            run_id,
            plan: format!("{} / {}", plan.procedure, plan.transport),
            finished_first,
            status_at_kill: status_of(&pool, run_id).await?,
            status_after_next: None,
        });
        i += 1;
    }

    // The last kill's next start: `history`, then `serve`.
    let history_ok = match kills.last() {
        Some(_) => {
            let serial = plans
                .values()
                .next()
                .map(|p| p.serial.clone())
                .unwrap_or_default();
            let out = Command::new(&station.strapcal)
                .args(["history", &serial, "--db"])
                .arg(&station.db)
                .output()?;
            out.status.success()
        }
        None => true,
    };
    if let Some(last) = kills.last_mut() {
        last.status_after_next = Some(status_of(&pool, last.run_id).await?);
    }
    let (serve_ok, serve_detail) = serve_once(&station).await?;
    let mut after_serve = Vec::new();
    for k in &kills {
        after_serve.push(status_of(&pool, k.run_id).await?);
    }
    pool.close().await;

    for plan in plans.values() {
        report.figure(
            format!("span {} / {}", plan.procedure, plan.transport),
            format!(
                "{:.0} ms (running row → exit, timing run)",
                plan.span.as_secs_f64() * 1e3
            ),
        );
    }
    let killed: Vec<(usize, &Kill)> = kills
        .iter()
        .enumerate()
        .filter(|(_, k)| k.status_at_kill == "running")
        .collect();
    report.figure(
        "kills",
        format!(
            "{} signals due: {} mid-run (status running at the kill), {} after the run ended ({}; {} of them before the signal was sent), drawn again",
            kills.len(),
            killed.len(),
            kills.len() - killed.len(),
            tally(
                kills
                    .iter()
                    .filter(|k| k.status_at_kill != "running")
                    .map(|k| k.status_at_kill.as_str())
            ),
            kills.iter().filter(|k| k.finished_first).count()
        ),
    );
    report.figure(
        "runs that ended before their running row was seen (drawn again)",
        unseen,
    );
    report.figure(
        "killed runs after the next start",
        tally(
            killed
                .iter()
                .filter_map(|(_, k)| k.status_after_next.as_deref()),
        ),
    );
    report.figure(
        "killed runs after the final serve",
        tally(killed.iter().map(|(i, _)| after_serve[*i].as_str())),
    );
    report.check(
        "clean timing runs passed",
        timing_failures.is_empty(),
        if timing_failures.is_empty() {
            format!("{} of {}", plans.len(), plans.len())
        } else {
            format!(
                "{} failed without a fault (tried again): {}",
                timing_failures.len(),
                timing_failures.join("; ")
            )
        },
    );
    report.check(
        "strapcal history after the last kill",
        history_ok,
        if history_ok { "exit 0" } else { "failed" },
    );
    report.check("strapcal serve after the last kill", serve_ok, serve_detail);
    let not_interrupted: Vec<String> = killed
        .iter()
        .filter(|(_, k)| k.status_after_next.as_deref() != Some("interrupted"))
        .map(|(_, k)| {
            format!(
                "run {} ({}): {}",
                k.run_id,
                k.plan,
                k.status_after_next.as_deref().unwrap_or("?")
            )
        })
        .collect();
    report.check(
        "every killed run interrupted after the next start",
        not_interrupted.is_empty() && !killed.is_empty(),
        if not_interrupted.is_empty() {
            format!("{} of {}", killed.len(), killed.len())
        } else {
            format!(
                "{} of {} not interrupted: {}",
                not_interrupted.len(),
                killed.len(),
                not_interrupted
                    .iter()
                    .take(5)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join("; ")
                    + if not_interrupted.len() > 5 {
                        "; …"
                    } else {
                        ""
                    }
            )
        },
    );
    audit::audit(&station.db).await?.report_into(&mut report);
    Ok(report)
}
