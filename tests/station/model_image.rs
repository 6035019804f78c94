//! The block's model for production through the binary: `strapcal nvm SERIAL -o FILE` in the
//! three formats, `strapcal nvm decode FILE` against the database, a damaged file, a file of
//! another database, and the consistency rule (a stale combination refused).

use std::path::Path;
use std::process::{Command, Output};

use strapcal_drivers::nvm::decode;

use crate::cli::strapcal;

fn config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("station.toml");
    std::fs::write(
        &path,
        "[channels]\nstages = 3\npilot_cycles = 5\ntarget_offset_u_v = 1e-6\nmax_cycles = 40\n\
         [sensors]\ndwell_s = 0.5\nrates_deg_s = [10.0, 30.0]\nverify_rates_deg_s = [20.0]\n",
    )
    .unwrap();
    path
}

fn run(cmd: &mut Command) -> (Output, String, String) {
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out, stdout, stderr)
}

fn calibrate(dir: &Path, db: &Path, serial: &str, procedure: &str) {
    let (out, stdout, stderr) = run(strapcal()
        .args([
            "calibrate",
            "--mock",
            "--serial",
            serial,
            "--procedure",
            procedure,
        ])
        .args(["--quiet", "--config"])
        .arg(config(dir))
        .arg("--db")
        .arg(db));
    assert!(out.status.success(), "stdout: {stdout}\nstderr: {stderr}");
}

#[test]
fn nvm_export_in_three_formats_decodes_and_matches_the_database() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    calibrate(dir.path(), &db, "SB-NVM-1", "full");
    let mut images = Vec::new();
    for format in ["bin", "ihex", "json"] {
        let file = dir.path().join(format!("model.{format}"));
        let (out, stdout, stderr) = run(strapcal()
            .args(["nvm", "SB-NVM-1", "--format", format, "-o"])
            .arg(&file)
            .arg("--db")
            .arg(&db));
        assert!(out.status.success(), "{format}: {stdout}{stderr}");
        assert!(stdout.contains("CRC-32C 0x"), "{stdout}");
        let (out, stdout, stderr) = run(strapcal()
            .args(["nvm", "decode"])
            .arg(&file)
            .arg("--db")
            .arg(&db));
        assert!(out.status.success(), "decode {format}: {stdout}{stderr}");
        for kind in ["channels", "accelerometer", "gyro"] {
            assert!(
                stdout.contains(&format!("{kind} set")) && stdout.contains("matches, current"),
                "{format}: {stdout}"
            );
        }
        images.push(std::fs::read(&file).unwrap());
    }
    // The binary decodes here too, with the serial and both sensor sections.
    let model = decode(&images[0]).unwrap();
    // The passing run wrote the same image into the block (protocol v2), and says so.
    let (out, stdout, _) = run(strapcal()
        .args(["coefficients", "SB-NVM-1", "--db"])
        .arg(&db));
    assert!(out.status.success());
    let view: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let crc = u32::from_le_bytes(images[0][12..16].try_into().unwrap());
    assert_eq!(view["model"]["outcome"], "active", "{view}");
    assert_eq!(view["model"]["image_crc"], i64::from(crc), "{view}");
    assert_eq!(view["model"]["image_len"], images[0].len() as i64);
    assert_eq!(model.metadata.serial, "SB-NVM-1");
    assert!(model.accelerometers.is_some() && model.gyros.is_some());
    assert_eq!(model.metadata.sets.len(), 3);
    // The JSON export carries the same bytes.
    let json: serde_json::Value = serde_json::from_slice(&images[2]).unwrap();
    let hex: String = images[0].iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(json["image_hex"], hex);

    // A bare `--mock` acceptance flashes the fresh simulated block with the current model
    // first, as a production line does, and accepts it.
    let (out, stdout, stderr) = run(strapcal()
        .args([
            "calibrate",
            "--mock",
            "--serial",
            "SB-NVM-1",
            "--procedure",
            "acceptance",
        ])
        .args(["--quiet", "--config"])
        .arg(config(dir.path()))
        .arg("--db")
        .arg(&db));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("PASSED"), "{stdout}");

    // A damaged file is refused, naming the CRC.
    let mut bad = images[0].clone();
    let last = bad.len() - 1;
    bad[last] ^= 0x10;
    let bad_file = dir.path().join("bad.bin");
    std::fs::write(&bad_file, &bad).unwrap();
    let (out, _, stderr) = run(strapcal()
        .args(["nvm", "decode"])
        .arg(&bad_file)
        .arg("--db")
        .arg(&db));
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr.contains("CRC-32C"), "{stderr}");

    // A file against another database: its sets are not stored there.
    let other = dir.path().join("other.db");
    calibrate(dir.path(), &other, "SB-NVM-2", "channels");
    let (out, stdout, stderr) = run(strapcal()
        .args(["nvm", "decode"])
        .arg(dir.path().join("model.bin"))
        .arg("--db")
        .arg(&other));
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(stdout.contains("not stored"), "{stdout}");
    assert!(
        stderr.contains("does not match the sets stored"),
        "{stderr}"
    );

    // A new channel calibration makes the sensor sets stale: the export is refused, and the
    // old file no longer names the current channel set.
    calibrate(dir.path(), &db, "SB-NVM-1", "channels");
    let (out, stdout, stderr) = run(strapcal()
        .args(["nvm", "SB-NVM-1", "-o"])
        .arg(dir.path().join("stale.bin"))
        .arg("--db")
        .arg(&db));
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(stderr.contains("stale combination"), "{stderr}");
    assert!(!dir.path().join("stale.bin").exists());
    let (out, stdout, _) = run(strapcal()
        .args(["nvm", "decode"])
        .arg(dir.path().join("model.bin"))
        .arg("--db")
        .arg(&db));
    assert!(
        out.status.success(),
        "the old sets are still stored: {stdout}"
    );
    assert!(
        stdout.contains("channels set") && stdout.contains("matches, not current"),
        "{stdout}"
    );

    // An unknown serial.
    let (out, _, stderr) = run(strapcal()
        .args(["nvm", "SB-NOBODY", "-o"])
        .arg(dir.path().join("x.bin"))
        .arg("--db")
        .arg(&db));
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr.contains("no block with serial SB-NOBODY"),
        "{stderr}"
    );
}

/// `strapcal mock-board --pty` as a block in another process with its positioner: `full`
/// writes the model into it, and a later `acceptance` run (a new station process) finds it
/// there and accepts the block — the block kept its NVM between runs, as hardware does.
#[test]
fn a_separate_board_process_keeps_its_model_between_full_and_acceptance() {
    let server = crate::support::MockBoardProcess::spawn(&["--pty", "--serial", "SB-PROC-1"]);
    let positioner = server.positioner.clone().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    for procedure in ["full", "acceptance"] {
        let (out, stdout, stderr) = run(strapcal()
            .args(["calibrate", "--port", &server.path, "--rig"])
            .arg(format!("serial:{positioner}"))
            .args(["--procedure", procedure, "--quiet", "--config"])
            .arg(config(dir.path()))
            .arg("--db")
            .arg(&db));
        assert!(out.status.success(), "{procedure}: {stdout}\n{stderr}");
        assert!(stdout.contains("PASSED"), "{procedure}: {stdout}");
    }
    let (_, stdout, _) = run(strapcal()
        .args(["coefficients", "SB-PROC-1", "--db"])
        .arg(&db));
    let view: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(view["acceptance"]["accepted"], true, "{view}");
    assert_eq!(view["model"]["outcome"], "active", "{view}");
    // The third pty is the block's chamber, answering in its serial protocol: its air is
    // the block's environment (25 °C).
    let chamber = server.chamber.clone().unwrap();
    let status = tokio::runtime::Runtime::new().unwrap().block_on(async {
        use strapcal_drivers::Chamber;
        let mut c = strapcal_drivers::chamber::open_serial_chamber(
            &chamber,
            &strapcal_drivers::chamber::SerialChamberSettings::default(),
        )
        .await
        .unwrap();
        c.status().await.unwrap()
    });
    assert!((status.air_c - 25.0).abs() < 0.5, "{status:?}");
}
