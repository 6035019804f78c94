//! Run lifecycle through the real binary: SIGINT / SIGTERM abort a run cleanly (stream
//! stopped, inputs restored, run stored `aborted`, exit 130 / 143), a `kill -9`ed run is
//! found by its expired lease and marked `interrupted` at the next station start, events
//! carry the time they happened.
//!
//! Every calibration here runs on a simulated block paced in wall time (`--realtime`), so a
//! run is long enough to be signalled mid-stream; waits poll the database file with a
//! generous bound (they wait for a state, they do not time anything).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use strapcal::storage::{RunStatus, RunSummary, Store};
use strapcal_drivers::SerialNumber;

use crate::support::MockBoardProcess;

/// Upper bound of every wait for a state (a run recorded, a process gone).
const WAIT: Duration = Duration::from_secs(60);

/// A noise recording of 10 minutes (wall time with `--realtime`) and a short lease.
const LONG_NOISE: &str =
    "[noise]\nduration_s = 600.0\n\n[lease]\nheartbeat_s = 0.2\nexpiry_s = 1.0\n";

/// A channel calibration of a few seconds in wall time: 3 stages of N = 5 cycles of 100.
const SHORT_CHANNELS: &str = "[channels]\nstages = 3\npilot_cycles = 5\nmin_cycles = 5\n\
                              max_cycles = 5\ntarget_offset_u_v = 1e-3\n";

fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

/// A database file, migrated by this process before any child opens it, and config files.
struct Station {
    dir: tempfile::TempDir,
    db: PathBuf,
}

impl Station {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("station.db");
        block_on(async {
            Store::open(&db).await.unwrap().close().await;
        });
        Self { dir, db }
    }

    fn config(&self, name: &str, text: &str) -> PathBuf {
        let path = self.dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    /// The runs of `serial`, newest first (reads the file as another process would).
    fn runs(&self, serial: &str) -> Vec<RunSummary> {
        let serial = SerialNumber::parse(serial).unwrap();
        block_on(async {
            let store = Store::open(&self.db).await.unwrap();
            let runs = store.history(&serial).await.unwrap();
            store.close().await;
            runs
        })
    }

    /// Waits until `serial` has a running run and returns it.
    fn wait_running(&self, serial: &str, child: &mut Child) -> RunSummary {
        let start = Instant::now();
        loop {
            if let Some(run) = self
                .runs(serial)
                .into_iter()
                .find(|r| r.status == RunStatus::Running)
            {
                return run;
            }
            if let Some(status) = child.try_wait().unwrap() {
                panic!("strapcal exited ({status}) before its run of {serial} was recorded");
            }
            assert!(start.elapsed() < WAIT, "no running run of {serial}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

fn block_on<T>(work: impl Future<Output = T>) -> T {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(work)
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .arg(format!("-{name}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success(), "kill -{name} failed");
}

/// Waits for `child` to exit (killing it after [`WAIT`]).
fn wait_exit(child: &mut Child) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > WAIT {
            let _ = child.kill();
            panic!("strapcal did not exit within {WAIT:?} of the signal");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `strapcal calibrate ARGS --quiet --db DB` as a child, its output discarded.
fn spawn_calibrate(db: &Path, args: &[&str]) -> Child {
    strapcal()
        .arg("calibrate")
        .args(args)
        .args(["--quiet", "--db"])
        .arg(db)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// The only run in `runs`.
fn only_run(runs: &[RunSummary]) -> &RunSummary {
    assert_eq!(runs.len(), 1, "{runs:#?}");
    &runs[0]
}

fn assert_aborted_by(run: &RunSummary, signal: &str) {
    assert_eq!(run.status, RunStatus::Aborted, "{run:#?}");
    let reason = run.reason.as_deref().unwrap_or_default();
    assert!(
        reason.contains(&format!("interrupted by {signal}")),
        "reason {reason:?}"
    );
    assert!(run.ended_at.is_some(), "{run:#?}");
    assert!(!run.is_current);
}

#[test]
fn sigint_mid_run_aborts_it_and_exits_130() {
    let station = Station::new();
    let config = station.config("long.toml", LONG_NOISE);
    let mut child = spawn_calibrate(
        &station.db,
        &[
            "--mock",
            "--realtime",
            "--procedure",
            "noise",
            "--serial",
            "LC-INT",
            "--config",
            config.to_str().unwrap(),
        ],
    );
    station.wait_running("LC-INT", &mut child);
    std::thread::sleep(Duration::from_millis(300)); // well inside the 600 s recording
    signal(&child, "INT");
    let status = wait_exit(&mut child);
    assert_eq!(status.code(), Some(130), "{status}");
    let runs = station.runs("LC-INT");
    assert_aborted_by(only_run(&runs), "SIGINT");
}

#[test]
fn sigterm_mid_run_leaves_the_board_ready_for_the_next_calibration() {
    let station = Station::new();
    let long = station.config("long.toml", LONG_NOISE);
    let short = station.config("short.toml", SHORT_CHANNELS);
    let board = MockBoardProcess::spawn(&["--pty", "--realtime", "--serial", "LC-TERM"]);
    let mut child = spawn_calibrate(
        &station.db,
        &[
            "--port",
            &board.path,
            "--procedure",
            "noise",
            "--config",
            long.to_str().unwrap(),
        ],
    );
    station.wait_running("LC-TERM", &mut child);
    std::thread::sleep(Duration::from_millis(300));
    signal(&child, "TERM");
    let status = wait_exit(&mut child);
    assert_eq!(status.code(), Some(143), "{status}");
    let runs = station.runs("LC-TERM");
    let aborted = only_run(&runs);
    assert_aborted_by(aborted, "SIGTERM");

    // The same board process, still alive: a streaming board would refuse CONFIGURE (Busy).
    let out = strapcal()
        .args(["calibrate", "--port", &board.path, "--quiet", "--config"])
        .arg(&short)
        .arg("--db")
        .arg(&station.db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let runs = station.runs("LC-TERM");
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[0].status, RunStatus::Passed);
    assert!(runs[0].is_current);

    // Events carry the time they happened: the plan is made after the pilot, and at least
    // 3 stages × 2 inputs + 2 verification acquisitions of 5 × 100 samples (4000 samples at
    // 1000 Hz, the block paced in wall time) come after it.
    let detail = block_on(async {
        let store = Store::open(&station.db).await.unwrap();
        store.run_detail(runs[0].id).await.unwrap().unwrap()
    });
    let plan = detail
        .events
        .iter()
        .find(|e| e.event.kind == "plan")
        .expect("a plan event");
    let at = chrono::DateTime::parse_from_rfc3339(&plan.event.at).unwrap();
    let ended = chrono::DateTime::parse_from_rfc3339(runs[0].ended_at.as_deref().unwrap()).unwrap();
    let after_plan_s = (ended - at).as_seconds_f64();
    // 4000 samples less one 64-sample batch per acquisition sent before the first pause.
    let least_s = (4000.0 - 8.0 * 64.0) / 1000.0;
    assert!(
        after_plan_s >= least_s,
        "plan event at {at}, run ended {ended}: {after_plan_s} s apart, expected ≥ {least_s} s"
    );
}

#[test]
fn a_killed_run_is_interrupted_at_the_next_start_and_never_shown_running() {
    let station = Station::new();
    let long = station.config("long.toml", LONG_NOISE);
    let serial = "LC-KILL";
    let out = strapcal()
        .args(["calibrate", "--mock", "--serial", serial, "--quiet", "--db"])
        .arg(&station.db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let passed = only_run(&station.runs(serial)).id;

    let mut child = spawn_calibrate(
        &station.db,
        &[
            "--mock",
            "--realtime",
            "--procedure",
            "noise",
            "--serial",
            serial,
            "--config",
            long.to_str().unwrap(),
        ],
    );
    let killed = station.wait_running(serial, &mut child).id;
    child.kill().unwrap(); // SIGKILL: no handler runs
    child.wait().unwrap();
    // The lease (expiry 1 s) runs out without heartbeats.
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(station.runs(serial)[0].status, RunStatus::Running);

    let serve = ServeProcess::spawn(&station.db);
    let (runs, devices, page) = block_on(async {
        let client = reqwest::Client::new();
        let get = |path: String| {
            let client = client.clone();
            async move { client.get(path).send().await.unwrap().text().await.unwrap() }
        };
        let runs = get(format!("{}/api/devices/{serial}/runs", serve.base)).await;
        let devices = get(format!("{}/api/devices", serve.base)).await;
        let page = get(format!("{}/devices/{serial}", serve.base)).await;
        (runs, devices, page)
    });
    let runs: Vec<RunSummary> = serde_json::from_str(&runs).unwrap();
    let run = runs.iter().find(|r| r.id == killed).unwrap();
    assert_eq!(run.status, RunStatus::Interrupted, "{run:#?}");
    let reason = run.reason.as_deref().unwrap_or_default();
    assert!(
        reason.contains("station stopped without finishing the run")
            && reason.contains(&format!("pid {}", child.id())),
        "reason {reason:?}"
    );
    assert!(run.ended_at.is_some() && !run.is_current);
    let devices: serde_json::Value = serde_json::from_str(&devices).unwrap();
    let device = devices["devices"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["serial"] == serial)
        .unwrap();
    assert_eq!(device["last_status"], "interrupted", "{device}");
    assert_eq!(device["current_run_id"], passed, "{device}");
    assert!(page.contains("status-interrupted"), "{page}");
    assert!(!page.contains("status-running"), "{page}");
    drop(serve);

    let out = strapcal()
        .args(["history", serial, "--db"])
        .arg(&station.db)
        .output()
        .unwrap();
    let history = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && history.contains("interrupted"),
        "{history}"
    );
    assert!(!history.contains("running"), "{history}");
    let current = block_on(async {
        let store = Store::open(&station.db).await.unwrap();
        store
            .current_coefficients(&SerialNumber::parse(serial).unwrap())
            .await
            .unwrap()
            .unwrap()
    });
    assert_eq!(current.run_id, passed);
}

/// A `strapcal serve --listen 127.0.0.1:0` process and its address; killed when dropped.
struct ServeProcess {
    child: Child,
    base: String,
}

impl ServeProcess {
    fn spawn(db: &Path) -> Self {
        let mut child = strapcal()
            .args(["serve", "--listen", "127.0.0.1:0", "--db"])
            .arg(db)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let base = loop {
            let line = lines.next().expect("serve printed its address").unwrap();
            if let Some(at) = line.find("http://") {
                break line[at..].trim().to_owned();
            }
        };
        // Keep draining stderr so the server never blocks on a full pipe.
        std::thread::spawn(move || lines.for_each(drop));
        Self { child, base }
    }
}

impl Drop for ServeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
