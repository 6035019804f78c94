//! The `strapcal` binary as a person uses it: calibrate a simulated block, look it up.

use std::process::Command;

use crate::support::MockBoardProcess;

pub(crate) fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

#[test]
fn calibrate_mock_then_coefficients_and_history() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let truth = dir.path().join("truth.json");
    let out = strapcal()
        .args([
            "calibrate",
            "--mock",
            "--serial",
            "SB-CLI-1",
            "--quiet",
            "--db",
        ])
        .arg(&db)
        .arg("--truth-out")
        .arg(&truth)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("SB-CLI-1") && stdout.contains("PASSED"),
        "{stdout}"
    );

    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(&truth).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 16, "offset and gain of 8 channels");
    for row in rows {
        for key in ["coefficient", "estimate", "truth", "u"] {
            assert!(row.get(key).is_some(), "{row}");
        }
        let z = (row["estimate"].as_f64().unwrap() - row["truth"].as_f64().unwrap())
            / row["u"].as_f64().unwrap();
        assert!(z.abs() < 5.0, "{row}");
    }

    let out = strapcal()
        .args(["coefficients", "SB-CLI-1", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["serial"], "SB-CLI-1");
    assert!(chrono::DateTime::parse_from_rfc3339(json["calibrated_at"].as_str().unwrap()).is_ok());
    let channels = json["channels"].as_array().unwrap();
    assert_eq!(channels.len(), 8);
    let keys: Vec<_> = channels[0].as_object().unwrap().keys().cloned().collect();
    assert_eq!(
        keys,
        ["gain", "gain_u", "index", "name", "offset_u_v", "offset_v"]
    );

    let out = strapcal()
        .args(["coefficients", "SB-CLI-1", "--format", "table", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("offset_u_v"));

    let out = strapcal()
        .args(["history", "SB-CLI-1", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("passed"));
}

#[test]
fn unknown_and_invalid_serials_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let out = strapcal()
        .args([
            "calibrate",
            "--mock",
            "--mock-transport",
            "direct",
            "--serial",
            "SB-CLI-2",
            "--quiet",
            "--db",
        ])
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let out = strapcal()
        .args(["coefficients", "NOPE-1", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no block with serial NOPE-1"), "{stderr}");

    let out = strapcal()
        .args(["coefficients", "bad/serial", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("'/'"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn malformed_config_names_file_and_key_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let config = dir.path().join("station.toml");
    std::fs::write(&config, "[channels]\nstages = \"five\"\n").unwrap();
    let out = strapcal()
        .args(["calibrate", "--mock", "--quiet", "--config"])
        .arg(&config)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("station.toml") && stderr.contains("stages"),
        "{stderr}"
    );
    assert!(!db.exists(), "nothing stored for a run that never started");
}

#[test]
fn failed_run_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let block = dir.path().join("block.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/block.toml"))
        .unwrap();
    std::fs::write(
        &block,
        text.replace("# saturate_channel = \"az\"", "saturate_channel = \"az\""),
    )
    .unwrap();
    let out = strapcal()
        .args([
            "calibrate",
            "--mock",
            "--mock-transport",
            "in-process",
            "--quiet",
            "--block",
        ])
        .arg(&block)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("FAILED") && stdout.contains("channel az"),
        "{stdout}"
    );
}

#[test]
fn mock_board_on_a_pty_is_calibrated_from_another_process() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let server = MockBoardProcess::spawn(&["--pty", "--serial", "SB-PTY-7"]);
    let path = server.path.clone();
    let out = strapcal()
        .args([
            "calibrate",
            "--quiet",
            "--port",
            &path,
            "--baud",
            "115200",
            "--db",
        ])
        .arg(&db)
        .output()
        .unwrap();
    drop(server);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("SB-PTY-7") && stdout.contains(&format!("serial:{path}")),
        "{stdout}"
    );
    let out = strapcal()
        .args(["history", "SB-PTY-7", "--format", "json", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    let runs: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(runs[0]["board"], format!("serial:{path}"));
    assert_eq!(runs[0]["status"], "passed");
}

#[test]
fn can_slcan_mock_board_is_calibrated_from_another_process() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let server =
        MockBoardProcess::spawn(&["--can-slcan-pty", "--node-id", "5", "--serial", "SB-CAN-5"]);
    let path = server.path.clone();
    let out = strapcal()
        .args([
            "calibrate",
            "--quiet",
            "--can",
            &format!("slcan:{path}@500000"),
            "--node-id",
            "5",
            "--db",
        ])
        .arg(&db)
        .output()
        .unwrap();
    drop(server);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("SB-CAN-5") && stdout.contains("PASSED"),
        "{stdout}"
    );
    // A wrong node id is a clear error, not a hang.
    let server = MockBoardProcess::spawn(&["--can-slcan-pty", "--node-id", "5"]);
    let path = server.path.clone();
    let out = strapcal()
        .args([
            "calibrate",
            "--quiet",
            "--can",
            &format!("slcan:{path}"),
            "--node-id",
            "9",
            "--db",
        ])
        .arg(&db)
        .output()
        .unwrap();
    drop(server);
    assert_eq!(out.status.code(), Some(1));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("node 9"), "{text}");
}
