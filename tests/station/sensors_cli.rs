//! The `full` procedure through the `strapcal` binary, the block on a pty: with the simulated
//! rig, with the simulated positioner on a second pty (the serial rig driver), and with the
//! operator-prompt rig, its prompts answered by this test through the process's stdin.

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};

fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

/// A quicker station configuration: 3 channel stages, 0.5 s dwells, one rate per sense.
fn write_config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("station.toml");
    std::fs::write(
        &path,
        "[channels]\nstages = 3\npilot_cycles = 5\ntarget_offset_u_v = 1e-6\nmax_cycles = 40\n\
         [sensors]\ndwell_s = 0.5\nrates_deg_s = [10.0, 30.0]\nverify_rates_deg_s = [20.0]\n",
    )
    .unwrap();
    path
}

fn check_truth(path: &Path) -> usize {
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    let mut sensor_rows = 0;
    for row in rows {
        let name = row["coefficient"].as_str().unwrap();
        let z = (row["estimate"].as_f64().unwrap() - row["truth"].as_f64().unwrap())
            / row["u"].as_f64().unwrap();
        assert!(z.abs() < 5.0, "{name}: z = {z}");
        if name.starts_with("accelerometer.") || name.starts_with("gyro.") {
            sensor_rows += 1;
        }
    }
    sensor_rows
}

fn run_full(rig: &str) -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path());
    let db = dir.path().join("station.db");
    let truth = dir.path().join("truth.json");
    let out = strapcal()
        .args([
            "calibrate",
            "--mock",
            "--serial",
            "SB-FULL-1",
            "--procedure",
            "full",
        ])
        .args(["--rig", rig, "--quiet", "--config"])
        .arg(&config)
        .arg("--db")
        .arg(&db)
        .arg("--truth-out")
        .arg(&truth)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("PASSED"), "{stdout}");
    // 12 accelerometer and 21 gyro parameters, each within 5 u of the simulated truth.
    assert_eq!(check_truth(&truth), 33);
    (dir, stdout)
}

#[test]
fn full_procedure_over_the_pty_with_the_simulated_rig_then_coefficients_export_and_fit() {
    let (dir, stdout) = run_full("sim");
    assert!(
        stdout.contains("bias [mg]") && stdout.contains("bias [°/h]"),
        "{stdout}"
    );
    let db = dir.path().join("station.db");

    let out = strapcal()
        .args(["coefficients", "SB-FULL-1", "--format", "json", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let view: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(view["channels"].as_array().unwrap().len(), 8);
    let accel = &view["accelerometer"];
    let gyro = &view["gyro"];
    for key in [
        "bias_mps2",
        "bias_u_mps2",
        "scale_misalignment",
        "scale_misalignment_u",
    ] {
        assert!(accel[key].is_array(), "accelerometer.{key}: {accel}");
    }
    for key in [
        "bias_rad_s",
        "scale_misalignment",
        "g_sensitivity_rad_s_per_mps2",
    ] {
        assert!(gyro[key].is_array(), "gyro.{key}: {gyro}");
    }
    let run_id = accel["run_id"].as_i64().unwrap();
    assert_eq!(gyro["run_id"].as_i64().unwrap(), run_id);
    assert_eq!(
        view["run_id"].as_i64().unwrap(),
        run_id,
        "one full run, three sets"
    );

    // Export the recorded segments and fit them offline: the same estimates.
    let csv = dir.path().join("run.csv");
    let out = strapcal()
        .args(["export", &run_id.to_string(), "--samples"])
        .arg(&csv)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (what, key, stored) in [("accel", "accelerometer", accel), ("gyro", "gyro", gyro)] {
        let out = strapcal()
            .args(["fit", what, "--format", "json", "--input"])
            .arg(&csv)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let fitted: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let fitted = &fitted[key];
        let (a, b) = (
            fitted["parameters"].as_array().unwrap(),
            stored["parameters"].as_array().unwrap(),
        );
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(b) {
            let (x, y) = (p["value"].as_f64().unwrap(), q["value"].as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-9 * y.abs().max(1e-6),
                "{what} {}: offline {x} vs station {y}",
                p["name"]
            );
        }
    }
}

#[test]
fn full_procedure_with_the_serial_positioner_on_a_second_pty() {
    run_full("sim-positioner");
}

/// Answers every operator prompt of a `strapcal calibrate --rig prompt` process with
/// `answer(i)` for the i-th prompt; returns the exit status, stdout and prompts seen.
fn answer_prompts(
    args: &[&str],
    dir: &Path,
    answer: impl Fn(usize) -> &'static str,
) -> (bool, String, usize) {
    const MARK: &str = "(a + Enter aborts): ";
    let config = write_config(dir);
    let mut child = strapcal()
        .args(args)
        .arg("--config")
        .arg(&config)
        .arg("--db")
        .arg(dir.join("station.db"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut seen = String::new();
    let mut prompts = 0;
    let mut buf = [0u8; 4096];
    loop {
        let n = stdout.read(&mut buf).unwrap();
        if n == 0 {
            break;
        }
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        while seen.matches(MARK).count() > prompts {
            let reply = answer(prompts);
            prompts += 1;
            // The process may have ended after an abort: a closed pipe is fine then.
            let _ = stdin.write_all(reply.as_bytes());
            let _ = stdin.flush();
        }
    }
    let status = child.wait().unwrap();
    (status.success(), seen, prompts)
}

/// The steps of run 1 that the motion test repeated (one entry per repeat).
fn repeated_steps(db: &Path) -> Vec<String> {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let store = strapcal::storage::Store::open(db).await.unwrap();
        let detail = store.run_detail(1).await.unwrap().unwrap();
        detail
            .events
            .iter()
            .filter(|e| e.event.kind == "motion")
            .map(|e| e.event.step.clone())
            .collect()
    })
}

#[test]
fn full_procedure_with_operator_prompts_answered_by_the_test() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "calibrate",
        "--mock",
        "--serial",
        "SB-PROMPT-1",
        "--procedure",
        "full",
        "--rig",
        "prompt",
        "--quiet",
    ];
    let (ok, out, prompts) = answer_prompts(&args, dir.path(), |_| "\n");
    assert!(ok, "{out}");
    // 6 fit + 4 verify positions (one prompt each) and 12 + 6 rate steps (position, set the
    // rate, stop: three prompts each), and again for every step the motion test repeated.
    let repeats = repeated_steps(&dir.path().join("station.db"));
    let expected = 10
        + 3 * 18
        + repeats
            .iter()
            .map(|s| if s.contains("rate") { 3 } else { 1 })
            .sum::<usize>();
    assert_eq!(prompts, expected, "repeated: {repeats:?}\n{out}");
    assert!(out.contains("Position the block: +X up"), "{out}");
    assert!(
        out.contains("Set the table turning at +10.000 °/s about block X"),
        "{out}"
    );
    assert!(out.contains("PASSED"), "{out}");

    // Aborted at the third prompt: the run is aborted and nothing becomes current.
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "calibrate",
        "--mock",
        "--serial",
        "SB-PROMPT-2",
        "--procedure",
        "full",
        "--rig",
        "prompt",
        "--quiet",
    ];
    let (ok, out, prompts) =
        answer_prompts(&args, dir.path(), |i| if i == 2 { "a\n" } else { "\n" });
    assert!(!ok, "{out}");
    assert_eq!(prompts, 3, "{out}");
    assert!(
        out.contains("ABORTED") && out.contains("operator aborted"),
        "{out}"
    );
    let coefficients = strapcal()
        .args(["coefficients", "SB-PROMPT-2", "--db"])
        .arg(dir.path().join("station.db"))
        .output()
        .unwrap();
    assert!(
        !coefficients.status.success(),
        "no current set after an abort"
    );
}
