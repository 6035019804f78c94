//! A noise run's terms in sensor units (issue 15 point 4) over a real loopback server and the
//! CLI: without sensor sets only volts with a stated reason; after a `full` calibration of the
//! same simulated block the JSON's gyro and accelerometer N and B equal the volts divided by
//! the stored sensitivity (computed here from the coefficients JSON and the configuration), and
//! the gyro's angle random walk matches the block's configured white noise converted by hand.
//! Block seed 1505, fixed.

use std::f64::consts::PI;

use serde_json::Value;
use strapcal::config::{Config, NoiseInput};
use strapcal::station::Procedure;
use strapcal_drivers::mock::block::SensorSpec;

use crate::http::Server;
use crate::noise::strapcal;
use crate::run_page::{escaped, sensor_config, sim_run};
use crate::support::{block, file_store};

const SEED: u64 = 1505;

/// Value and u of `term` in a term list of the noise JSON.
fn term(terms: &Value, symbol: &str) -> (f64, f64, String) {
    let t = terms
        .as_array()
        .unwrap_or_else(|| panic!("no terms: {terms}"))
        .iter()
        .find(|t| t["term"] == symbol)
        .unwrap_or_else(|| panic!("no term {symbol} in {terms}"));
    (
        t["value"].as_f64().unwrap(),
        t["u"].as_f64().unwrap(),
        t["unit"].as_str().unwrap().to_owned(),
    )
}

fn channel<'a>(json: &'a Value, name: &str) -> &'a Value {
    json.as_array()
        .unwrap()
        .iter()
        .find(|c| c["channel"] == name)
        .unwrap_or_else(|| panic!("no channel {name}"))
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    ((a - b) / b).abs() < rel
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn noise_terms_in_sensor_units_follow_the_current_sensor_sets() {
    let (dir, store) = file_store().await;
    // The noise run's block has bias instability on gy and ay so that B shows (the
    // calibration runs without it: its verification would see it); gx keeps white noise only
    // (its N is compared with the block's truth).
    let spec = block(SEED);
    let index = |name: &str| spec.channels.iter().position(|c| c.name == name).unwrap();
    let (gx, gy, ay) = (index("gx"), index("gy"), index("ay"));
    let mut noisy = spec.clone();
    noisy.channels[gy].bias_instability_v = 5e-6;
    noisy.channels[ay].bias_instability_v = 5e-6;
    let mut station = sensor_config().station;
    station.noise.duration_s = 200.0;
    station.noise.input = NoiseInput::Sensor;
    let config = Config::from_station(station).unwrap();
    let serial = spec.serial.to_string();
    let server = Server::start(store.clone()).await;

    // A noise run before any calibration: volts, and a reason instead of sensor units.
    let noise = sim_run(&noisy, Procedure::Noise, &config, &store).await;
    let (status, json) = server.get_json(&format!("/api/runs/{noise}/noise")).await;
    assert_eq!(status, 200, "{json}");
    for c in json.as_array().unwrap() {
        assert!(
            c["sensor_terms"].is_null() && c["sensor_scale"].is_null(),
            "{c}"
        );
        let why = c["sensor_units_reason"].as_str().unwrap();
        assert!(why.contains("no calibration set"), "{why}");
        assert!(!c["terms"].as_array().unwrap().is_empty());
    }
    let (_, page) = server.get(&format!("/runs/{noise}/noise")).await;
    assert!(page.contains("No sensor units"), "{page}");

    // After a full calibration the same run's terms come in sensor units too.
    let full = sim_run(&spec, Procedure::Full, &config, &store).await;
    let (status, coefficients) = server
        .get_json(&format!("/api/devices/{serial}/coefficients"))
        .await;
    assert_eq!(status, 200);
    let (status, json) = server.get_json(&format!("/api/runs/{noise}/noise")).await;
    assert_eq!(status, 200);
    let gain = |name: &str| -> f64 {
        coefficients["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == name)
            .unwrap()["gain"]
            .as_f64()
            .unwrap()
    };
    let diagonal = |kind: &str, k: usize| -> f64 {
        coefficients[kind]["scale_misalignment"][k][k]
            .as_f64()
            .unwrap()
    };
    let s = &config.station.sensors;
    // Volts per °/s and per m/s² of each channel, from the stored sets and the configuration.
    let v_per_deg_s = |name: &str, k: usize| gain(name) * diagonal("gyro", k) * s.gyro_v_per_deg_s;
    let v_per_mps2 = |name: &str, k: usize| {
        gain(name) * diagonal("accelerometer", k) * s.accel_v_per_g / s.g_unit_mps2
    };
    let mut figures = Vec::new();
    for (name, k) in [("gx", 0), ("gy", 1), ("ay", 1)] {
        let c = channel(&json, name);
        assert!(c["sensor_units_reason"].is_null(), "{c}");
        let scale = &c["sensor_scale"];
        assert_eq!(scale["sensor_run_id"], full, "{scale}");
        assert_eq!(scale["axis"], ["x", "y", "z"][k]);
        let kind = if name.starts_with('g') {
            "gyro"
        } else {
            "accelerometer"
        };
        assert_eq!(scale["kind"], kind);
        assert_eq!(
            scale["channel_set_id"],
            coefficients[kind]["channel_set_id"]
        );
        assert_eq!(scale["stale"], false);
        let (n_v, n_u_v, _) = term(&c["terms"], "N");
        let (n, n_u, n_unit) = term(&c["sensor_terms"], "N");
        if kind == "gyro" {
            assert_eq!(n_unit, "°/√h");
            assert!(
                close(n, n_v / v_per_deg_s(name, k) * 60.0, 1e-9),
                "{name} N {n}"
            );
        } else {
            assert_eq!(n_unit, "m/s/√h");
            assert!(
                close(n, n_v / v_per_mps2(name, k) * 60.0, 1e-9),
                "{name} N {n}"
            );
        }
        // u grows by the scale factor's relative u, in quadrature.
        assert!(
            n_u >= n * n_u_v / n_v * (1.0 - 1e-9),
            "{name}: u {n_u} of {n}"
        );
        if name != "gx" {
            let (b_v, _, _) = term(&c["terms"], "B");
            let (b, _, unit) = term(&c["sensor_terms"], "B");
            let expected = if kind == "gyro" {
                assert_eq!(unit, "°/h");
                b_v / v_per_deg_s(name, k) * 3600.0
            } else {
                assert_eq!(unit, "µg");
                b_v / v_per_mps2(name, k) / 9.80665 * 1e6
            };
            assert!(close(b, expected, 1e-9), "{name} B {b} vs {expected}");
            figures.push(format!("{name} B = {b:.4} {unit}"));
        }
        figures.push(format!("{name} N = {n:.4e} ± {n_u:.1e} {n_unit}"));
    }
    // The temperature channels have no sensor set.
    let t1 = channel(&json, "t1");
    assert!(t1["sensor_terms"].is_null());
    assert!(
        t1["sensor_units_reason"]
            .as_str()
            .unwrap()
            .contains("not an accelerometer or gyro channel"),
        "{t1}"
    );

    // gx's ARW against the block's own white noise (plus the ADC's lsb/√12), through the
    // block's true output scale: N = σ/√rate / (V/(°/s)) · 60 °/√h.
    let SensorSpec::Gyro {
        scale_error_ppm,
        v_per_deg_s: nominal,
        ..
    } = spec.channels[gx].sensor
    else {
        panic!("gx is a gyro");
    };
    let lsb_v = spec.adc.full_scale_v / f64::from(1u32 << (spec.adc.bits - 1));
    let white_v = spec.channels[gx].noise_v.hypot(lsb_v / 12f64.sqrt());
    let rate = f64::from(config.station.noise.sample_rate_hz);
    let true_v_per_deg_s =
        nominal * (1.0 + scale_error_ppm * 1e-6) * (1.0 + spec.channels[gx].adc_gain_error);
    let truth = white_v / rate.sqrt() / true_v_per_deg_s * 60.0;
    let (n, n_u, _) = term(&channel(&json, "gx")["sensor_terms"], "N");
    println!(
        "block seed {SEED}: gx ARW {n:.5e} ± {n_u:.1e} °/√h vs {truth:.5e} from the block \
         ({:.1} µV per sample at {rate} Hz, {true_v_per_deg_s:.5} V/(°/s)); {}",
        spec.channels[gx].noise_v * 1e6,
        figures.join(", ")
    );
    assert!(
        (n - truth).abs() < 4.0 * n_u && close(n, truth, 0.05),
        "block seed {SEED}: gx ARW {n:e} ± {n_u:e} vs {truth:e} °/√h"
    );
    // `1 rad/s = 180/π °/s` is what the JSON's SI scale says.
    let scale = &channel(&json, "gx")["sensor_scale"];
    assert!(close(
        scale["v_per_si_unit"].as_f64().unwrap(),
        v_per_deg_s("gx", 0) * 180.0 / PI,
        1e-12
    ));

    // The page shows the sensor units next to the volts, and the sets they come from.
    let (status, page) = server.get(&format!("/runs/{noise}/noise")).await;
    assert_eq!(status, 200);
    for part in ["°/√h", "°/h", "m/s/√h", "µg", "V/√Hz", "sensor value ± u"] {
        assert!(page.contains(&escaped(part)), "missing {part}");
    }
    let gyro_set = scale["sensor_set_id"].as_i64().unwrap();
    assert!(page.contains(&format!("gyro set #{gyro_set}")), "{page}");

    // The CLI prints and exports the same figures.
    let db = dir.path().join("strapcal.db");
    let out = strapcal()
        .args(["noise", &noise.to_string(), "--format", "csv", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = String::from_utf8(out.stdout).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("channel,term,value,u,unit,significant,sensor_value,sensor_u,sensor_unit")
    );
    let row = csv
        .lines()
        .find(|l| l.starts_with("gx,N,"))
        .unwrap_or_else(|| panic!("{csv}"));
    let cells: Vec<&str> = row.split(',').collect();
    assert_eq!(cells[8], "°/√h");
    assert!(close(cells[6].parse().unwrap(), n, 1e-12), "{row}");
    assert!(
        csv.lines()
            .any(|l| l.starts_with("t1,N,") && l.ends_with(",,,"))
    );
    let out = strapcal()
        .args(["noise", &noise.to_string(), "--db"])
        .arg(&db)
        .output()
        .unwrap();
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success());
    for part in [
        "°/√h",
        "µg",
        "V/√Hz",
        &format!("gyro set {gyro_set} (run {full})"),
    ] {
        assert!(table.contains(part), "missing {part}: {table}");
    }

    // A new channel set makes the sensor sets stale: the scale keeps the gain of the channel
    // set they were fitted against, and says so.
    let channels_run = sim_run(&spec, Procedure::Channels, &config, &store).await;
    let (_, json) = server.get_json(&format!("/api/runs/{noise}/noise")).await;
    let scale = &channel(&json, "gx")["sensor_scale"];
    assert_eq!(scale["stale"], true, "{scale}");
    assert_eq!(
        scale["channel_set_id"],
        coefficients["gyro"]["channel_set_id"]
    );
    assert_eq!(scale["channel_run_id"], full);
    assert_ne!(channels_run, full);
    assert_eq!(scale["gain"].as_f64().unwrap(), gain("gx"));
    let (stale_n, _, _) = term(&channel(&json, "gx")["sensor_terms"], "N");
    assert_eq!(stale_n, n);
    let out = strapcal()
        .args(["noise", &full.to_string(), "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no noise analysis"));
}

/// `strapcal calibrate --procedure noise` prints the terms in sensor units after its summary
/// once the block has sensor sets (a `full` run before), and says why not before.
#[test]
fn calibrate_procedure_noise_prints_sensor_units() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    let config = dir.path().join("station.toml");
    std::fs::write(&config, "[noise]\nduration_s = 5.0\n").unwrap();
    let calibrate = |procedure: &str| {
        let out = strapcal()
            .args(["calibrate", "--mock", "--serial", "SB-UNITS-1", "--quiet"])
            .args(["--procedure", procedure, "--config"])
            .arg(&config)
            .arg("--db")
            .arg(&db)
            .output()
            .unwrap();
        let stdout = String::from_utf8(out.stdout).unwrap();
        assert!(
            out.status.success(),
            "{procedure}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        stdout
    };
    let before = calibrate("noise");
    assert!(
        before.contains("terms in volts and sensor units"),
        "{before}"
    );
    assert!(before.contains("no calibration set"), "{before}");
    calibrate("full");
    let after = calibrate("noise");
    // A 5 s recording shows N on every channel (B, K need longer ones).
    for part in [
        "°/√h",
        "m/s/√h",
        "gyro set",
        "accelerometer set",
        "zero input",
    ] {
        assert!(after.contains(part), "missing {part}: {after}");
    }
}
