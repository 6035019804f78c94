//! Procedure `thermal` through the `strapcal` binary (the block and the simulated chamber
//! each on a pseudo-terminal, through the real serial drivers), then `strapcal compensate`,
//! `strapcal coefficients` and `strapcal fit thermal`; and the HTTP route
//! `GET /api/devices/{serial}/thermal`.

use std::path::Path;
use std::process::Command;

use serde_json::Value;
use strapcal::storage::Store;
use strapcal_drivers::chamber::ChamberFaults;

use crate::http::Server;
use crate::thermal::{run_thermal, thermal_block, thermal_config};

fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

/// examples/block-thermal.toml with a block that follows the air in minutes, not half hours.
fn write_block(dir: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/block-thermal.toml"
    ))
    .unwrap()
    .replace("tau_s = 1800.0", "tau_s = 200.0")
    .replace("t2_tau_s = 300.0", "t2_tau_s = 30.0");
    assert!(text.contains("tau_s = 200.0") && text.contains("t2_tau_s = 30.0"));
    let path = dir.join("block.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn write_config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("station.toml");
    std::fs::write(
        &path,
        "[channels]\nstages = 3\npilot_cycles = 5\ntarget_offset_u_v = 1e-6\nmax_cycles = 40\n\
         [sensors]\ndwell_s = 0.5\nrates_deg_s = [10.0, 30.0]\nverify_rates_deg_s = [20.0]\n\
         [thermal]\nsetpoints_c = [-40.0, -10.0, 10.0, 25.0, 40.0, 60.0]\nheld_out_c = [10.0]\n",
    )
    .unwrap();
    path
}

#[test]
fn thermal_through_the_binary_then_compensate_coefficients_and_refit() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let out = strapcal()
        .args(["calibrate", "--mock", "--procedure", "thermal"])
        .args(["--chamber", "sim-serial", "--quiet", "--block"])
        .arg(write_block(dir.path()))
        .arg("--config")
        .arg(write_config(dir.path()))
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // compensate: JSON with every model at 0 °C, u > 0.
    let out = strapcal()
        .args([
            "compensate",
            "SB-THERMAL-01",
            "--temperature",
            "0",
            "--format",
            "json",
        ])
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["temperature_c"], 0.0);
    let names = json["accelerometer"]["names"].as_array().unwrap();
    assert!(names.iter().any(|n| n == "b_x"), "{names:?}");
    assert!(
        json["gyro"]["u"]
            .as_array()
            .unwrap()
            .iter()
            .all(|u| u.as_f64().unwrap() > 0.0)
    );

    // The table names the range; outside it the command refuses, naming it, exit 1.
    let out = strapcal()
        .args(["compensate", "SB-THERMAL-01", "--temperature", "-12.5"])
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && table.contains("at -12.5 °C") && table.contains("b_x"),
        "{table}"
    );
    let out = strapcal()
        .args(["compensate", "SB-THERMAL-01", "--temperature", "85"])
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(err.contains("85") && err.contains("outside"), "{err}");
    let out = strapcal()
        .args(["compensate", "NO-SUCH-1", "--temperature", "0"])
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no block with serial NO-SUCH-1"));

    // coefficients carries the set; fit thermal re-fits it from its points.
    let out = strapcal()
        .args(["coefficients", "SB-THERMAL-01"])
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(out.status.success());
    let coefficients = dir.path().join("coefficients.json");
    std::fs::write(&coefficients, &out.stdout).unwrap();
    let view: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(view["thermal"]["method"], "soak");
    let refit = dir.path().join("refit.json");
    let out = strapcal()
        .args(["fit", "thermal", "--order", "3", "--input"])
        .arg(&coefficients)
        .arg("--output")
        .arg(&refit)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let refit: Value = serde_json::from_slice(&std::fs::read(&refit).unwrap()).unwrap();
    for group in ["accelerometer", "gyro", "channels"] {
        let params = refit[group]["model"]["parameters"].as_array().unwrap();
        assert!(params.iter().all(|p| p["order"] == 3), "{group}");
        assert!(
            !refit[group]["model"]["shared_covariance"].is_null(),
            "{group}"
        );
    }
    // Something that is not a thermal set is refused, naming the file.
    let out = strapcal()
        .args(["fit", "thermal", "--input"])
        .arg(write_config(dir.path()))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("station.toml"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_thermal_route_answers_parameters_at_a_temperature_and_names_bad_requests() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("strapcal.db")).await.unwrap();
    let spec = thermal_block(64_000);
    let serial = spec.serial.to_string();
    let out = run_thermal(spec, &thermal_config(), &store, ChamberFaults::default()).await;
    assert!(out.set.is_some(), "{:?}", out.report.reason);
    let server = Server::start(store).await;

    let (status, json) = server
        .get_json(&format!("/api/devices/{serial}/thermal?temperature_c=-5.5"))
        .await;
    assert_eq!(status, 200, "{json}");
    assert_eq!(json["temperature_c"], -5.5);
    assert_eq!(
        json["accelerometer"]["values"].as_array().unwrap().len(),
        12
    );
    let (status, json) = server
        .get_json(&format!("/api/devices/{serial}/coefficients"))
        .await;
    assert_eq!(status, 200);
    assert_eq!(json["thermal"]["run_id"], out.report.run_id.unwrap());

    for (query, code, needle) in [
        ("", 400, "temperature_c= is missing"),
        (
            "?temperature_c=warm",
            400,
            "invalid ?temperature_c=\\\"warm\\\"",
        ),
        ("?temperature_c=NaN", 400, "invalid ?temperature_c"),
        ("?temperature_c=95", 400, "outside"),
    ] {
        let (status, body) = server
            .get(&format!("/api/devices/{serial}/thermal{query}"))
            .await;
        assert_eq!(status, code, "{query}: {body}");
        assert!(body.contains(needle), "{query}: {body}");
    }
    let (status, body) = server
        .get("/api/devices/NO-SUCH-1/thermal?temperature_c=0")
        .await;
    assert_eq!(status, 404, "{body}");
    let (status, body) = server
        .get("/api/devices/..bad/thermal?temperature_c=0")
        .await;
    assert_eq!(status, 400, "{body}");
}

/// The thermal plan of [`write_config`] for a manual chamber, the chamber asked every 30 s
/// of block time (a reading typed each time).
fn write_prompt_config(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("station-prompt.toml");
    std::fs::write(
        &path,
        "[channels]\nstages = 3\npilot_cycles = 5\ntarget_offset_u_v = 1e-6\nmax_cycles = 40\n\
         [sensors]\ndwell_s = 0.5\nrates_deg_s = [10.0, 30.0]\nverify_rates_deg_s = [20.0]\n\
         [thermal]\nsetpoints_c = [-40.0, -10.0, 10.0, 25.0, 40.0, 60.0]\nheld_out_c = [10.0]\n\
         status_interval_s = 30.0\n",
    )
    .unwrap();
    path
}

/// What an operator answered and saw.
struct Operated {
    ok: bool,
    stdout: String,
    stderr: String,
    prompts: usize,
}

/// Runs `strapcal calibrate --mock --procedure thermal --chamber prompt` on the thermal
/// block and answers each prompt (the text up to and including its "(a + Enter aborts): ")
/// with `reply(text, i)`; `None` closes stdin (end of input).
fn operate(dir: &Path, mut reply: impl FnMut(&str, usize) -> Option<String>) -> Operated {
    use std::io::{Read, Write};
    use std::process::Stdio;
    const MARK: &str = "(a + Enter aborts): ";
    let mut child = strapcal()
        .args(["calibrate", "--mock", "--procedure", "thermal"])
        .args(["--chamber", "prompt", "--quiet", "--block"])
        .arg(write_block(dir))
        .arg("--config")
        .arg(write_prompt_config(dir))
        .arg("--db")
        .arg(dir.join("station.db"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take();
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let errors = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let mut seen = String::new();
    let mut answered = 0; // byte offset after the last answered prompt
    let mut prompts = 0;
    let mut buf = [0u8; 4096];
    loop {
        let n = stdout.read(&mut buf).unwrap();
        if n == 0 {
            break;
        }
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        while let Some(at) = seen[answered..].find(MARK) {
            let end = answered + at + MARK.len();
            let answer = reply(&seen[..end], prompts);
            prompts += 1;
            answered = end;
            match (answer, stdin.as_mut()) {
                // The process may have ended after an abort: a closed pipe is fine then.
                (Some(text), Some(pipe)) => {
                    let _ = pipe.write_all(text.as_bytes());
                    let _ = pipe.flush();
                }
                (None, _) => stdin = None,
                (Some(_), None) => {}
            }
        }
    }
    let status = child.wait().unwrap();
    Operated {
        ok: status.success(),
        stdout: seen,
        stderr: errors.join().unwrap(),
        prompts,
    }
}

/// The last "the chamber display reads X °C" in `text`.
fn displayed(text: &str) -> Option<String> {
    const DISPLAY: &str = "the chamber display reads ";
    let at = text.rfind(DISPLAY)? + DISPLAY.len();
    Some(text[at..].split(" °C").next()?.to_owned())
}

#[test]
fn thermal_with_a_manual_chamber_answered_by_the_operator() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let mut setpoints = Vec::new();
    let mut readings = 0;
    let run = operate(dir.path(), |text, _| {
        let prompt = &text[text.rfind('\n').map_or(0, |i| i + 1)..];
        if prompt.contains("reference probe reading") {
            // The operator reads the chamber's display and types it.
            readings += 1;
            let shown = displayed(text).expect("a display line before each reading");
            return Some(format!("{shown}\n"));
        }
        if prompt.starts_with("Press Enter when the chamber is set to") {
            let at = text.rfind("Set the chamber to ").expect("the instruction");
            setpoints.push(text[at..].lines().next().unwrap().to_owned());
        }
        Some("\n".to_owned())
    });
    let transcript = format!("{}\n--- stderr\n{}", run.stdout, run.stderr);
    assert!(run.ok, "{transcript}");
    assert!(run.stdout.contains("PASSED"), "{transcript}");
    // Each setpoint set by the operator, then readings typed off the display; stopped at the
    // end.
    assert_eq!(
        setpoints,
        [-40, -10, 10, 25, 40, 60]
            .map(|c| format!("Set the chamber to {c}.00 °C, ramp 2.00 °C/min.")),
        "{transcript}"
    );
    assert!(readings >= 3, "{readings} readings\n{transcript}");
    assert!(
        run.stdout
            .contains("Stop the chamber (heating and cooling off)."),
        "{transcript}"
    );
    assert_eq!(run.prompts, readings + setpoints.len() + 1, "{transcript}");

    // A thermal set is stored and current; its temperature sensors are calibrated against
    // the readings the operator typed.
    let out = strapcal()
        .args(["coefficients", "SB-THERMAL-01", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let view: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(view["thermal"]["method"], "soak", "{view}");
    let sensors = view["thermal"]["temperature_sensors"].as_array().unwrap();
    assert_eq!(sensors.len(), 2, "{view}");
}

#[test]
fn a_manual_chamber_aborted_or_left_by_the_operator_aborts_the_thermal_run() {
    for (how, needle) in [
        (
            "abort",
            "operator aborted at: the chamber is set to -40.00 °C",
        ),
        (
            "end of input",
            "operator input closed while waiting for: the reference probe reading",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let run = operate(dir.path(), |text, _| {
            let prompt = &text[text.rfind('\n').map_or(0, |i| i + 1)..];
            match how {
                "abort" => Some("a\n".to_owned()),
                _ if prompt.contains("reference probe reading") => None,
                _ => Some("\n".to_owned()),
            }
        });
        let transcript = format!("{}\n--- stderr\n{}", run.stdout, run.stderr);
        assert!(!run.ok, "{how}: {transcript}");
        assert!(
            transcript.contains(&format!("manual chamber (prompt:stdin): {needle}")),
            "{how}: {transcript}"
        );
        assert!(!run.stdout.contains("PASSED"), "{how}: {transcript}");
        // Nothing became current.
        let out = strapcal()
            .args(["coefficients", "SB-THERMAL-01", "--db"])
            .arg(dir.path().join("station.db"))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            !out.status.success() || !text.contains("\"thermal\": {"),
            "{how}: a current set after the operator left: {text}"
        );
    }
}
