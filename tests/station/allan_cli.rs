//! `strapcal allan` through the binary: the octave-grid rows and terms of a CSV recording,
//! and clear errors for bad input. The recording is seeded (seed 11).

use std::path::Path;

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

use crate::noise::run;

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
        &[
            "--rate", "100", "--column", "ax", "--unit", "mV", "--format", "json",
        ],
        &csv,
    );
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cols = json.as_array().unwrap();
    assert_eq!(cols.len(), 1);
    assert_eq!(cols[0]["column"], "ax");
    assert_eq!(cols[0]["allan"]["points"].as_array().unwrap().len(), 12);
    assert_eq!(cols[0]["terms"]["white_density"]["unit"], "mV/√Hz");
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
