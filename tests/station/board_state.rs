//! Boards in unknown states (issue #9): the station calibrates a block a vanished host left
//! streaming, on every transport; refuses a board of another protocol version before
//! anything beyond IDENTIFY; and the simulated block outlives a calibrating process killed
//! mid-stream (real child processes, SIGKILL).

use std::time::Duration;

use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, RunContext, calibrate};
use strapcal::storage::RunStatus;
use strapcal_drivers::mock::SimDevice;
use strapcal_drivers::mock::tap::tapped_in_process;
use strapcal_drivers::protocol::{Request, msg};

use crate::cli::strapcal;
use crate::support::MockBoardProcess;
use crate::support::{block, file_store, open, quick_config};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_block_left_streaming_is_calibrated_on_every_transport() {
    // On main every one of these aborted with "refused CONFIGURE: Busy".
    for (seed, transport) in [
        (91, MockTransport::Direct),
        (92, MockTransport::InProcess),
        (93, MockTransport::Pty),
        (94, MockTransport::CanSim),
    ] {
        let (_dir, store) = file_store().await;
        let config = quick_config();
        let mut spec = block(seed);
        spec.faults.already_streaming = true;
        let mut opened = open(spec, transport, &config).await;
        let report = calibrate(
            opened.board.as_mut(),
            &config,
            &store,
            &RunContext::default(),
            &NoProgress,
        )
        .await
        .unwrap();
        assert_eq!(
            report.status,
            RunStatus::Passed,
            "{transport:?}: {:?}",
            report.reason
        );
    }
}

#[tokio::test]
async fn a_board_of_protocol_version_3_gets_nothing_beyond_identify() {
    let (_dir, store) = file_store().await;
    let config = quick_config();
    // A v1 IDENTITY body (no capability list) under version number 3.
    let mut spec = block(95);
    spec.protocol_version = 1;
    let (mut board, tap) = tapped_in_process(
        SimDevice::new(spec),
        config.link_settings(),
        Box::new(|payload| {
            if payload.first() == Some(&msg::IDENTITY) {
                payload[1] = 3;
            }
            true
        }),
    );
    let report = calibrate(
        &mut board,
        &config,
        &store,
        &RunContext::default(),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_ne!(report.status, RunStatus::Passed);
    let reason = report.reason.unwrap_or_default();
    assert!(
        reason.contains("speaks protocol version 3; this station speaks versions 1 and 2 only"),
        "{reason}"
    );
    assert_eq!(
        tap.requests(),
        [Request::Identify],
        "no request beyond IDENTIFY"
    );
    assert!(
        store
            .current_coefficients(&block(95).serial)
            .await
            .unwrap()
            .is_none()
    );
}

#[test]
fn the_mock_board_outlives_a_calibration_killed_mid_stream() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let config = dir.path().join("quick.toml");
    std::fs::write(
        &config,
        "[channels]\nstages = 3\npilot_cycles = 5\nmin_cycles = 5\nmax_cycles = 40\n",
    )
    .unwrap();
    let log = dir.path().join("mock-board.log");
    let mut server = MockBoardProcess::spawn_with_stderr(
        &[
            "--pty",
            "--realtime",
            "--serial",
            "SB-KILL-1",
            "--log",
            "warn",
        ],
        std::fs::File::create(&log).unwrap().into(),
    );
    let path = server.path.clone();
    let calibrate_port = || {
        let mut command = strapcal();
        command
            .args(["calibrate", "--quiet", "--port", &path, "--config"])
            .arg(&config)
            .arg("--db")
            .arg(&db);
        command
    };
    let mut first = calibrate_port()
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // In real time the quick calibration streams for several seconds; kill it in the middle.
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        first.try_wait().unwrap().is_none(),
        "the first calibration is still running"
    );
    first.kill().unwrap(); // SIGKILL
    first.wait().unwrap();
    // Long enough for the pty's buffer to fill while nobody reads.
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        server.child.try_wait().unwrap().is_none(),
        "mock-board is still running"
    );
    assert!(
        std::path::Path::new(&path).exists(),
        "its pty is still there"
    );

    let out = calibrate_port().output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("SB-KILL-1") && stdout.contains("PASSED"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    drop(server);
    let log = std::fs::read_to_string(&log).unwrap();
    assert!(
        log.contains("host gone / line full") && log.contains(&path),
        "{log}"
    );
}

#[test]
fn mock_board_already_streaming_is_calibrated_over_its_pty() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let server = MockBoardProcess::spawn(&["--pty", "--already-streaming", "--serial", "SB-STR-1"]);
    let out = strapcal()
        .args(["calibrate", "--quiet", "--port", &server.path, "--db"])
        .arg(&db)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("PASSED"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
