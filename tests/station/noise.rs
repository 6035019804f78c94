//! Noise characterization through the binary (`strapcal allan`) and on the simulated block's
//! noise types. Seeds are fixed and named in failure messages.

use std::path::Path;
use std::process::{Command, Output};

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::Request;
use strapcal_drivers::{InputSource, SerialNumber};
use strapcal_procedures::allan::analyze;

fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

fn run(args: &[&str], input: &Path) -> Output {
    strapcal()
        .args(["allan", "--input"])
        .arg(input)
        .args(args)
        .output()
        .unwrap()
}

/// Two columns of white noise (densities 1e-4 and 3e-4 V/√Hz at 100 Hz), seed 11.
fn write_csv(path: &Path, rows: usize) {
    let mut rng = SmallRng::seed_from_u64(11);
    let mut text = String::from("ax,gz\n");
    for _ in 0..rows {
        let a: f64 = rng.sample(StandardNormal);
        let b: f64 = rng.sample(StandardNormal);
        text.push_str(&format!("{},{}\n", 1e-3 * a, 0.5 + 3e-3 * b));
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn allan_cli_prints_the_octave_grid_and_terms() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("rec.csv");
    write_csv(&csv, 5000);
    let out = run(&["--rate", "100"], &csv);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // m = 1 … 2048 (2·2048 ≤ 5000 < 2·4096): 12 rows per column.
    for col in ["ax", "gz"] {
        let rows: Vec<&str> = stdout
            .lines()
            .filter(|l| l.starts_with(&format!("{col},")) && l.split(',').count() == 6)
            .filter(|l| {
                l.split(',')
                    .nth(1)
                    .is_some_and(|c| c.parse::<f64>().is_ok())
            })
            .collect();
        assert_eq!(rows.len(), 12, "{col}: {stdout}");
        let first: Vec<&str> = rows[0].split(',').collect();
        assert_eq!(first[1].parse::<f64>().unwrap(), 0.01);
        assert_eq!(first[5], "4999", "n_terms at m = 1");
        let (lo, adev, hi): (f64, f64, f64) = (
            first[3].parse().unwrap(),
            first[2].parse().unwrap(),
            first[4].parse().unwrap(),
        );
        assert!(lo < adev && adev < hi);
    }
    assert!(stdout.contains("column,tau_s,adev,ci_low,ci_high,n_terms"));
    let n_row = stdout
        .lines()
        .find(|l| l.starts_with("gz,N,"))
        .unwrap_or_else(|| panic!("no N term for gz: {stdout}"));
    let cells: Vec<&str> = n_row.split(',').collect();
    let (n, u): (f64, f64) = (cells[2].parse().unwrap(), cells[3].parse().unwrap());
    assert_eq!(cells[4], "V/√Hz");
    assert!(
        (n - 3e-4).abs() < 3.0 * u,
        "N = {n} ± {u}, truth 3e-4 (seed 11)"
    );

    let out = run(
        &["--rate", "100", "--column", "ax", "--format", "json"],
        &csv,
    );
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cols = json.as_array().unwrap();
    assert_eq!(cols.len(), 1);
    assert_eq!(cols[0]["column"], "ax");
    assert_eq!(cols[0]["allan"]["points"].as_array().unwrap().len(), 12);
    assert_eq!(cols[0]["terms"]["white_density"]["unit"], "V/√Hz");
}

#[test]
fn allan_cli_rejects_bad_input_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.csv");
    write_csv(&good, 100);
    let bad_cell = dir.path().join("bad.csv");
    std::fs::write(&bad_cell, "ax,ay\n1.0,2.0\n1.5,oops\n").unwrap();
    let empty_col = dir.path().join("empty.csv");
    std::fs::write(&empty_col, "ax\n").unwrap();
    let missing = dir.path().join("missing.csv");
    for (input, args, expected) in [
        (&missing, vec!["--rate", "100"], "missing.csv"),
        (
            &bad_cell,
            vec!["--rate", "100"],
            "row 3, column \"ay\": \"oops\"",
        ),
        (
            &empty_col,
            vec!["--rate", "100"],
            "column \"ax\" has 0 sample(s)",
        ),
        (&good, vec!["--rate", "0"], "--rate must be a positive"),
        (&good, vec!["--rate", "-5"], "--rate must be a positive"),
        (
            &good,
            vec!["--rate", "100", "--column", "zz"],
            "no column \"zz\"",
        ),
    ] {
        let out = run(&args, input);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}

/// Zero-input volts of channel 0 of a simulated block whose channel 0 has `edit` applied.
fn simulated_zero(edit: impl Fn(&mut BlockSpec), samples: usize, rate_hz: u32) -> Vec<f64> {
    let mut spec = BlockSpec::random(21, SerialNumber::parse("SIM-NOISE").unwrap());
    edit(&mut spec);
    let lsb_v = spec.adc.full_scale_v / f64::from(1u32 << (spec.adc.bits - 1));
    let mut device = SimDevice::new(spec);
    let _ = device.handle(Request::Configure {
        sample_rate_hz: rate_hz,
        channel_mask: 1,
    });
    let _ = device.handle(Request::SetInput {
        channel_mask: 1,
        input: InputSource::Zero,
    });
    let _ = device.handle(Request::StartStream);
    (0..samples)
        .map(|_| f64::from(device.next_sample().expect("streaming").codes[0]) * lsb_v)
        .collect()
}

#[test]
fn simulated_bias_instability_shows_a_flicker_floor() {
    // B = 20 µV, white 1 µV per sample at 100 Hz: the floor 0.664·B = 13 µV dominates from
    // τ ≈ 1 s to the longest correlation time (1000 s).
    let b_v = 20e-6;
    let y = simulated_zero(
        |s| {
            s.channels[0].noise_v = 1e-6;
            s.channels[0].bias_instability_v = b_v;
        },
        1 << 18,
        100,
    );
    let noise = analyze(y, 100.0, "V", 0.95, 0).unwrap();
    let floor: Vec<f64> = noise
        .allan
        .points
        .iter()
        .filter(|p| (2.0..=200.0).contains(&p.tau_s))
        .map(|p| p.dev / 0.664)
        .collect();
    assert!(floor.len() >= 5);
    for b in &floor {
        assert!(
            (b / b_v - 1.0).abs() < 0.5,
            "block seed 21: B read {b:e} vs {b_v:e}: {floor:?}"
        );
    }
    let terms = noise.terms.unwrap();
    let fitted = terms.bias_instability.expect("B visible");
    assert_eq!(fitted.unit, "V");
    assert!(
        (fitted.value / b_v - 1.0).abs() < 0.4,
        "block seed 21: {fitted:?}"
    );
}

#[test]
fn simulated_ramp_and_ripple_are_visible() {
    let y = simulated_zero(
        |s| {
            s.channels[0].noise_v = 5e-6;
            s.channels[0].ramp_v_per_s = 1e-6;
        },
        1 << 17,
        100,
    );
    let terms = analyze(y, 100.0, "V", 0.95, 0).unwrap().terms.unwrap();
    let r = terms.rate_ramp.expect("ramp visible");
    assert!((r.value / 1e-6 - 1.0).abs() < 0.1, "block seed 21: {r:?}");
    // A channel ripple of 10 µV at 7 Hz raises σ_A at τ ≈ half its period above the white
    // level, and averages out over whole periods.
    let plain = simulated_zero(|s| s.channels[0].noise_v = 1e-6, 1 << 14, 100);
    let rippled = simulated_zero(
        |s| {
            s.channels[0].noise_v = 1e-6;
            s.channels[0].ripple_amplitude_v = 10e-6;
            s.channels[0].ripple_hz = 7.0;
        },
        1 << 14,
        100,
    );
    let a = analyze(plain, 100.0, "V", 0.95, 0).unwrap();
    let b = analyze(rippled, 100.0, "V", 0.95, 0).unwrap();
    let at = |n: &strapcal_procedures::allan::ChannelNoise, m: usize| {
        n.allan.points.iter().find(|p| p.m == m).unwrap().dev
    };
    assert!(
        at(&b, 8) > 3.0 * at(&a, 8),
        "{} vs {}",
        at(&b, 8),
        at(&a, 8)
    );
}
