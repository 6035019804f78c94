//! Shared helpers of the station tests: configurations, simulated blocks, stores.

use strapcal::config::{Config, StationConfig};
use strapcal::selector::MockTransport;
use strapcal::station::boards::{OpenedBoard, open_mock};
use strapcal::storage::Store;
use strapcal_drivers::SerialNumber;
use strapcal_drivers::mock::{BlockSpec, Pacing};

/// A quicker configuration than the default, still well inside the physics: 3 stages.
pub fn quick_config() -> Config {
    let mut station = StationConfig::default();
    station.channels.stages = 3;
    station.channels.pilot_cycles = 5;
    station.channels.target_offset_u_v = 1e-6;
    station.channels.min_cycles = 5;
    station.channels.max_cycles = 40;
    station.link.answer_timeout_ms = 300;
    station.link.sample_timeout_ms = 500;
    station.link.retries = 1;
    Config::from_station(station).expect("valid configuration")
}

/// A simulated block drawn from `seed`, serial `T-<seed>`.
pub fn block(seed: u64) -> BlockSpec {
    BlockSpec::random(
        seed,
        SerialNumber::parse(&format!("T-{seed}")).expect("valid serial"),
    )
}

/// Opens `spec` on `transport`.
pub async fn open(spec: BlockSpec, transport: MockTransport, config: &Config) -> OpenedBoard {
    open_mock(spec, transport, config, Pacing::Simulated)
        .await
        .expect("mock board opens")
}

/// A store on a fresh SQLite file; keep the directory alive as long as the store.
pub async fn file_store() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(&dir.path().join("strapcal.db"))
        .await
        .expect("store opens");
    (dir, store)
}

/// A `strapcal mock-board` process and the pty paths it printed; killed when dropped.
pub struct MockBoardProcess {
    /// The process.
    pub child: std::process::Child,
    /// The pty it serves the block on (`--pty`) or its slcan adapter (`--can-slcan-pty`).
    pub path: String,
    /// `--pty`: the simulated positioner's pty.
    pub positioner: Option<String>,
    /// `--pty`: the simulated chamber's pty.
    pub chamber: Option<String>,
}

impl MockBoardProcess {
    /// Starts `strapcal mock-board ARGS` and reads the pty path from its first stdout line.
    pub fn spawn(args: &[&str]) -> Self {
        Self::spawn_with_stderr(args, std::process::Stdio::null())
    }

    /// [`MockBoardProcess::spawn`] with its stderr (the log) going to `stderr`.
    pub fn spawn_with_stderr(args: &[&str], stderr: std::process::Stdio) -> Self {
        use std::io::{BufRead, BufReader};
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_strapcal"))
            .arg("mock-board")
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(stderr)
            .spawn()
            .unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut line = || {
            let mut text = String::new();
            out.read_line(&mut text).unwrap();
            text.trim().to_owned()
        };
        let first = line();
        let (path, positioner, chamber) = match first.strip_prefix("board: ") {
            Some(board) => {
                let positioner = line();
                let chamber = line();
                (
                    board.to_owned(),
                    positioner.strip_prefix("positioner: ").map(str::to_owned),
                    chamber.strip_prefix("chamber: ").map(str::to_owned),
                )
            }
            None => (first, None, None),
        };
        assert!(path.starts_with("/dev/pts/"), "mock-board printed {path:?}");
        if args.contains(&"--pty") {
            for p in [&positioner, &chamber] {
                assert!(
                    p.as_deref().is_some_and(|p| p.starts_with("/dev/pts/")),
                    "mock-board printed {p:?}"
                );
            }
        }
        Self {
            child,
            path,
            positioner,
            chamber,
        }
    }
}

impl Drop for MockBoardProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
