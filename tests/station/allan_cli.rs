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

/// Runs `strapcal allan` on `text` (written to `name`): exit code, stdout, stderr.
fn allan_on(dir: &Path, name: &str, text: &str, args: &[&str]) -> (Option<i32>, String, String) {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let out = run(args, &path);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `n` rows of two columns of white noise (seed 12), no header.
fn noise_rows(n: usize, scale: f64) -> String {
    let mut rng = SmallRng::seed_from_u64(12);
    let mut text = String::new();
    for _ in 0..n {
        let a: f64 = rng.sample(StandardNormal);
        let b: f64 = rng.sample(StandardNormal);
        text.push_str(&format!("{:e},{:e}\n", scale * a, scale * (1.0 + b)));
    }
    text
}

#[test]
fn allan_refuses_non_finite_results_naming_the_column() {
    let dir = tempfile::tempdir().unwrap();
    // Finite samples whose squares overflow f64: the deviation would be inf.
    let text = format!("ax,gz\n{}", noise_rows(200, 1e300));
    let (code, stdout, stderr) = allan_on(dir.path(), "huge.csv", &text, &["--rate", "100"]);
    assert_eq!(code, Some(1), "stdout: {stdout}\nstderr: {stderr}");
    assert!(
        stderr.contains("huge.csv")
            && stderr.contains("column \"ax\"")
            && stderr.contains("not finite"),
        "{stderr}"
    );
    assert!(!stdout.contains("inf"), "{stdout}");
    // One sane column next to it: still refused, naming the bad one.
    let mut text = String::from("ok,big\n");
    for (k, line) in noise_rows(200, 1.0).lines().enumerate() {
        let first = line.split(',').next().unwrap();
        text.push_str(&format!("{first},{:e}\n", 1e300 * (1.0 + (k % 7) as f64)));
    }
    let (code, _, stderr) = allan_on(dir.path(), "mixed.csv", &text, &["--rate", "100"]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("column \"big\""), "{stderr}");
}

#[test]
fn allan_header_bom_no_header_and_duplicates() {
    let dir = tempfile::tempdir().unwrap();
    let rows = noise_rows(500, 1e-3);
    // A UTF-8 byte-order mark (spreadsheet export) is not part of the first name.
    let (code, stdout, stderr) = allan_on(
        dir.path(),
        "bom.csv",
        &format!("\u{feff}ax,gz\n{rows}"),
        &["--rate", "100", "--column", "ax"],
    );
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.lines().any(|l| l.starts_with("ax,")), "{stdout}");
    assert!(!stdout.contains('\u{feff}'));

    // No header: the first sample is not silently taken as a column name.
    let (code, stdout, stderr) = allan_on(dir.path(), "bare.csv", &rows, &["--rate", "100"]);
    assert_eq!(code, Some(1), "{stdout}");
    assert!(
        stderr.contains("row 1 is not a header") && stderr.contains("--no-header"),
        "{stderr}"
    );
    // … unless --no-header: columns named 1, 2, and the first row is a sample.
    let (code, stdout, stderr) = allan_on(
        dir.path(),
        "bare.csv",
        &rows,
        &["--rate", "100", "--no-header", "--format", "json"],
    );
    assert_eq!(code, Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let cols = json.as_array().unwrap();
    assert_eq!(cols.len(), 2);
    assert_eq!(cols[0]["column"], "1");
    assert_eq!(cols[1]["column"], "2");
    assert_eq!(cols[0]["samples"], 500, "the first row is data");
    let (code, stdout, _) = allan_on(
        dir.path(),
        "bare.csv",
        &rows,
        &["--rate", "100", "--no-header", "--column", "2"],
    );
    assert_eq!(code, Some(0));
    assert!(stdout.lines().any(|l| l.starts_with("2,")), "{stdout}");

    // Duplicate column names: two blocks with one label would be ambiguous.
    let (code, _, stderr) = allan_on(
        dir.path(),
        "dup.csv",
        &format!("ax,ax\n{rows}"),
        &["--rate", "100"],
    );
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("duplicate column name \"ax\" (columns 1 and 2)"),
        "{stderr}"
    );

    // A quoted name with a comma is one column (RFC 4180), and is quoted on output.
    let (code, stdout, stderr) = allan_on(
        dir.path(),
        "quoted.csv",
        &format!("\"a,x\",gz\n{rows}"),
        &["--rate", "100"],
    );
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.lines().any(|l| l.starts_with("\"a,x\",")),
        "{stdout}"
    );
}

#[test]
fn allan_bytes_entry_point_never_panics_on_garbage() {
    use strapcal::cli::allan::{AllanInput, analyze_bytes};
    let options = AllanInput {
        rate_hz: 100.0,
        column: None,
        unit: "V",
        no_header: false,
    };
    const ALPHABET: &[u8] = b"0123456789.,e-+\n\r\"ax#\xef\xbb\xbf\xff ";
    let mut rng = SmallRng::seed_from_u64(13);
    for case in 0..300 {
        let len = rng.random_range(0..200);
        let bytes: Vec<u8> = (0..len)
            .map(|_| ALPHABET[rng.random_range(0..ALPHABET.len())])
            .collect();
        // An error or a result; never a panic (seed 13, case printed on failure).
        let _ = std::panic::catch_unwind(|| analyze_bytes(&bytes, &options))
            .unwrap_or_else(|_| panic!("case {case}: panicked on {bytes:?}"));
    }
}
