//! Recorded sensor segments: the CSV (docs/sensor-csv.md) through `strapcal fit accel|gyro`
//! on synthetic data with known errors, its error messages and the write → read round trip
//! (storage and export: `sensor_segments.rs`; plausibility: `fit_plausibility.rs`). Seeds are
//! fixed and named in messages.

use std::path::Path;
use std::process::Output;

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal::sensor_csv::{CsvMetadata, HEADER, SegmentRecording, read_segments, write_segments};
use strapcal_procedures::sensor::segments::{
    SegmentSpec, SegmentUse, true_rate_rad_per_s, true_specific_force_m_per_s2,
};
use strapcal_procedures::sensor::{
    Site, orientation_from_gravity_dir, rate_table_segments, six_positions,
};

use crate::noise::strapcal;

/// Per-sample white noise: specific force (m/s²) and rate (rad/s).
const SIGMA_F: f64 = 2e-3;
const SIGMA_W: f64 = 5e-5;
const SAMPLES: usize = 400;
const SEED: u64 = 2026;

/// A site other than the default, so the test sees that the CSV's metadata is used.
pub(crate) const SITE: Site = Site {
    latitude_deg: 48.15,
    height_m: 520.0,
};

pub(crate) struct Truth {
    s: Matrix3<f64>,
    b: Vector3<f64>,
    m: Matrix3<f64>,
    bg: Vector3<f64>,
    g_sens: Matrix3<f64>,
}

pub(crate) fn truth() -> Truth {
    Truth {
        s: Matrix3::new(
            1.0003, 4e-4, -2e-4, -3e-4, 0.9998, 6e-4, 1e-4, -5e-4, 1.0001,
        ),
        b: Vector3::new(0.012, -0.025, 0.008),
        m: Matrix3::new(1.04, 2e-3, -1e-3, -1.5e-3, 0.97, 8e-4, 5e-4, -7e-4, 1.02),
        bg: Vector3::new(4e-5, -6e-5, 2e-5),
        g_sens: Matrix3::new(2e-6, 3e-7, -4e-7, -2e-7, -3e-6, 5e-7, 1e-7, 4e-7, 1.5e-6),
    }
}

/// Six face positions and 12 rate-table segments to fit; three tilted static positions and
/// one rate segment to verify; white noise from `seed`.
pub(crate) fn synthetic_segments(t: &Truth, seed: u64) -> Vec<SegmentRecording> {
    let g = SITE.gravity_m_per_s2().unwrap();
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut specs: Vec<(Rotation3<f64>, Vector3<f64>, SegmentUse)> = six_positions()
        .into_iter()
        .map(|c| (c, Vector3::zeros(), SegmentUse::Fit))
        .collect();
    for r in rate_table_segments(&[0.3, 1.0]) {
        let c = orientation_from_gravity_dir(&r.gravity_dir_block, 0.0).unwrap();
        specs.push((c, r.table_rate_block_rad_per_s, SegmentUse::Fit));
    }
    for (dir, heading) in [
        (Vector3::new(1.0, 1.0, 1.0), 0.4),
        (Vector3::new(-1.0, 0.5, 2.0), 2.0),
        (Vector3::new(0.3, -1.0, -0.7), -1.1),
    ] {
        let c = orientation_from_gravity_dir(&dir, heading).unwrap();
        specs.push((c, Vector3::zeros(), SegmentUse::Verify));
    }
    let up_z = orientation_from_gravity_dir(&-Vector3::z(), 0.7).unwrap();
    specs.push((up_z, Vector3::new(0.0, 0.0, 0.5), SegmentUse::Verify));
    specs
        .into_iter()
        .enumerate()
        .map(|(k, (c, rate, use_))| {
            // Ids with gaps, so nothing depends on ids being 0, 1, 2, …
            let spec = SegmentSpec {
                id: 10 + 3 * k as u32,
                use_,
                c_block_from_ned: c,
                table_rate_block_rad_per_s: rate,
            };
            let a = true_specific_force_m_per_s2(&spec, g);
            let w = true_rate_rad_per_s(&spec, &SITE);
            let f = t.s * a + t.b;
            let om = t.m * w + t.bg + t.g_sens * a;
            let samples = (0..SAMPLES)
                .map(|_| {
                    let mut x = [0.0; 6];
                    for i in 0..3 {
                        let nf: f64 = rng.sample(StandardNormal);
                        let nw: f64 = rng.sample(StandardNormal);
                        x[i] = f[i] + SIGMA_F * nf;
                        x[3 + i] = om[i] + SIGMA_W * nw;
                    }
                    x
                })
                .collect();
            SegmentRecording {
                spec,
                samples,
                temperature_v: Vec::new(),
            }
        })
        .collect()
}

pub(crate) fn write_csv(path: &Path, segments: &[SegmentRecording]) {
    let meta = CsvMetadata {
        serial: Some("SB-SYN-1".into()),
        run_id: None,
        latitude_deg: Some(SITE.latitude_deg),
        height_m: Some(SITE.height_m),
        ..CsvMetadata::default()
    };
    let file = std::fs::File::create(path).unwrap();
    write_segments(std::io::BufWriter::new(file), &meta, segments).unwrap();
}

pub(crate) fn fit(args: &[&str], input: &Path) -> Output {
    strapcal()
        .arg("fit")
        .args(args)
        .arg("--input")
        .arg(input)
        .output()
        .unwrap()
}

pub(crate) fn json_of(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "seed {SEED}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("fit prints JSON")
}

pub(crate) fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Every parameter within 4 u of `truth(name)`; every verification residual within 4 u of 0.
fn check(view: &serde_json::Value, truth: impl Fn(&str) -> f64, expected_params: usize) {
    let params = view["parameters"].as_array().unwrap();
    assert_eq!(params.len(), expected_params);
    for p in params {
        let name = p["name"].as_str().unwrap();
        let (value, u) = (num(&p["value"]), num(&p["u"]));
        let t = truth(name);
        assert!(u > 0.0, "{name}: u = {u}");
        assert!(
            (value - t).abs() <= 4.0 * u,
            "seed {SEED}: {name} = {value:e} ± {u:e}, truth {t:e}"
        );
    }
    let residuals = view["residuals"].as_array().unwrap();
    let verify: Vec<_> = residuals.iter().filter(|r| r["use"] == "verify").collect();
    assert!(!verify.is_empty());
    for r in &verify {
        for i in 0..3 {
            let (value, u) = (num(&r["value"][i]), num(&r["u"][i]));
            assert!(
                value.abs() <= 4.0 * u,
                "seed {SEED}: verification residual of segment {} axis {i}: {value:e} ± {u:e}",
                r["segment"]
            );
        }
    }
    assert!(residuals.iter().any(|r| r["use"] == "fit"));
}

fn matrix_entry(m: &Matrix3<f64>, name: &str) -> f64 {
    let axis = |c: u8| (c - b'x') as usize;
    let b = name.as_bytes();
    m[(axis(b[2]), axis(b[3]))]
}

#[test]
fn fit_recovers_synthetic_accelerometer_and_gyro_errors() {
    let t = truth();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("segments.csv");
    let segments = synthetic_segments(&t, SEED);
    write_csv(&csv, &segments);
    let g = SITE.gravity_m_per_s2().unwrap();

    let json = json_of(&fit(&["accel", "--format", "json"], &csv));
    let acc = &json["accelerometer"];
    assert_eq!(acc["version"], 1);
    assert_eq!(acc["model"], "linear");
    // The CSV's `# latitude_deg` / `# height_m` give the site, hence g.
    assert!((num(&acc["gravity_mps2"]) - g).abs() < 1e-12);
    check(
        acc,
        |name| match &name[..2] {
            "S_" => matrix_entry(&t.s, name),
            "b_" => t.b[(name.as_bytes()[2] - b'x') as usize],
            _ => panic!("unexpected parameter {name}"),
        },
        12,
    );
    // Accelerometer residuals only at the static segments: 6 fit + 3 verify.
    assert_eq!(acc["residuals"].as_array().unwrap().len(), 9);

    let json = json_of(&fit(&["gyro", "--format", "json"], &csv));
    let gy = &json["gyro"];
    assert_eq!(gy["g_sensitivity_model"], "full");
    assert_eq!(num(&gy["latitude_deg"]), SITE.latitude_deg);
    assert_eq!(num(&gy["height_m"]), SITE.height_m);
    check(
        gy,
        |name| match &name[..2] {
            "M_" => matrix_entry(&t.m, name),
            "G_" => matrix_entry(&t.g_sens, name),
            "b_" => t.bg[(name.as_bytes()[2] - b'x') as usize],
            _ => panic!("unexpected parameter {name}"),
        },
        21,
    );
    assert_eq!(gy["residuals"].as_array().unwrap().len(), segments.len());

    // A wrong site (flags override the metadata) shows: the scale factors move by Δg/g.
    let json = json_of(&fit(
        &[
            "accel",
            "--format",
            "json",
            "--latitude-deg",
            "0",
            "--height-m",
            "0",
        ],
        &csv,
    ));
    let s_xx = num(&json["accelerometer"]["scale_misalignment"][0][0]);
    let expected = t.s[(0, 0)] * g / 9.780_325_335_9;
    assert!((s_xx - expected).abs() < 1e-4, "{s_xx} vs {expected}");

    // The text table: datasheet units and every segment's residual.
    let out = fit(&["accel", "--pendulosity", "--format", "text"], &csv);
    // Six face positions do not determine χ: a clear error naming the file.
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("segments.csv") && stderr.contains("degenerate"),
        "{stderr}"
    );
    let out = fit(&["gyro", "--g-sensitivity", "per-axis"], &csv);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in [
        "gyro_x_bias",
        "°/h",
        "%",
        "mrad",
        "(°/h)/g",
        "verify",
        "SB-SYN-1",
    ] {
        assert!(text.contains(needle), "{needle:?} missing in:\n{text}");
    }
    let out = fit(&["accel"], &csv);
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in ["accel_x_bias", "mg", "ppm", "mrad", "verify"] {
        assert!(text.contains(needle), "{needle:?} missing in:\n{text}");
    }
}

#[test]
fn fit_rejects_bad_csv_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let header = strapcal::sensor_csv::HEADER;
    let row =
        |seg: u32, down: &str, f_x: &str| format!("{seg},fit,{down},0,1,0,0,0,0,{f_x},0,0,0,0,0\n");
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "header.csv",
            format!("# serial = X\nsegment,use,down_x\n{}", row(0, "1,0,0", "1")),
            vec!["header.csv", "line 2", "expected the header line"],
        ),
        (
            // Found by the sensor_csv fuzz target: a serial with a carriage return was read,
            // then refused by the writer (the CSV could not be written back).
            "serial.csv",
            format!("# serial = SB\r0\n{header}\n{}", row(0, "1,0,0", "1")),
            vec![
                "serial.csv",
                "line 1",
                "metadata serial = \"SB\\r0\" is not a serial number",
            ],
        ),
        (
            "number.csv",
            format!(
                "# comment\n{header}\n{}{}{}",
                row(0, "1,0,0", "1"),
                row(0, "1,0,0", "2"),
                row(0, "1,0,0", "oops")
            ),
            vec![
                "number.csv",
                "line 5, column 12 (f_x_mps2)",
                "\"oops\" is not a number",
            ],
        ),
        (
            "nan.csv",
            format!(
                "{header}\n{}{}",
                row(0, "1,0,0", "1"),
                row(0, "1,0,0", "NaN")
            ),
            vec!["line 3, column 12 (f_x_mps2)", "not a finite number"],
        ),
        (
            "spec.csv",
            format!(
                "{header}\n{}{}",
                row(4, "1,0,0", "1"),
                row(4, "-1,0,0", "1")
            ),
            vec![
                "spec.csv",
                "line 3, column 3 (down_x)",
                "segment 4 changes its down_x",
            ],
        ),
        (
            "columns.csv",
            format!("{header}\n1,fit,1,0,0\n"),
            vec!["line 2", "5 column(s), the header has 17"],
        ),
        (
            "unit.csv",
            format!("{header}\n{}{}", row(2, "2,0,0", "1"), row(2, "2,0,0", "1")),
            vec!["line 2, column 3 (down_x)", "segment #2", "unit vector"],
        ),
        (
            "short.csv",
            format!(
                "{header}\n{}{}",
                row(0, "1,0,0", "1"),
                row(1, "-1,0,0", "1")
            ),
            vec!["line 2", "segment 0 has 1 sample(s), need at least 2"],
        ),
        (
            "again.csv",
            format!(
                "{header}\n{}{}{}{}{}",
                row(0, "1,0,0", "1"),
                row(0, "1,0,0", "1"),
                row(1, "-1,0,0", "1"),
                row(1, "-1,0,0", "1"),
                row(0, "1,0,0", "1")
            ),
            vec!["line 6", "contiguous"],
        ),
        (
            "empty.csv",
            String::new(),
            vec!["empty.csv", "no header line"],
        ),
        (
            "binary.csv",
            "\u{0}\u{1}garbage,,,\n\n".into(),
            vec!["binary.csv", "line 1"],
        ),
    ];
    for (name, text, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        for triad in ["accel", "gyro"] {
            let out = fit(&[triad], &path);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
            for e in &expected {
                assert!(stderr.contains(e), "{name}: {e:?} not in {stderr}");
            }
            assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        }
    }
    // Invalid UTF-8.
    let path = dir.path().join("latin1.csv");
    std::fs::write(&path, b"# caf\xe9\n").unwrap();
    let out = fit(&["accel"], &path);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("latin1.csv: line 1"), "{stderr}");
    // A missing file.
    let out = fit(&["gyro"], &dir.path().join("missing.csv"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr.contains("missing.csv"), "{stderr}");
    // Too few segments: a valid file with one static fit position.
    let path = dir.path().join("one.csv");
    std::fs::write(
        &path,
        format!("{header}\n{}{}", row(0, "1,0,0", "1"), row(0, "1,0,0", "2")),
    )
    .unwrap();
    for triad in ["accel", "gyro"] {
        let out = fit(&[triad], &path);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains("one.csv") && stderr.contains("fit"),
            "{stderr}"
        );
    }
}

#[test]
fn reader_round_trips_the_writer_bit_for_bit() {
    let mut segments = synthetic_segments(&truth(), 7);
    // Extremes of the f64 range and signed zero survive too.
    let mut extreme = segments[0].clone();
    extreme.spec.id = 9999;
    extreme.samples = vec![
        [f64::MAX, f64::MIN_POSITIVE, 5e-324, -0.0, 1e-300, -1e300],
        [
            1e15,
            9.999_999_999_999_999e14,
            1e-4,
            9.999e-5,
            -7.292115e-5,
            0.1 + 0.2,
        ],
    ];
    segments.push(extreme);
    // Temperatures on every segment but the first (a segment without them has empty cells).
    for (i, s) in segments.iter_mut().enumerate().skip(1) {
        s.temperature_v = (0..s.samples.len())
            .map(|k| [0.25 + 1e-7 * k as f64, -0.0 + 3e-5 * i as f64])
            .collect();
    }
    let mut meta = CsvMetadata {
        serial: Some("SB-1".into()),
        run_id: Some(42),
        latitude_deg: Some(-33.9),
        height_m: Some(-12.5),
        gravity_mps2: Some(9.796_123_456_789),
        sample_rate_hz: Some(1000.0),
        dwell_samples: Some(2000),
        table_rate_u_ppm: Some(2.5),
        temperature_channels: Some(["temp a".into(), "t,2".into()]),
        temperature_v_per_c: Some(0.01),
        temperature_offset_v: Some(-0.5),
    };
    let mut text = Vec::new();
    write_segments(&mut text, &meta, &segments).unwrap();
    let back = read_segments(text.as_slice()).unwrap();
    assert_eq!(back.metadata, meta);
    assert_same(&back.segments, &segments);
    assert!(back.segments[0].temperature_v.is_empty());
    for (a, b) in back.segments.iter().zip(&segments) {
        let bits = |t: &[[f64; 2]]| t.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&a.temperature_v),
            bits(&b.temperature_v),
            "segment {}",
            a.spec.id
        );
    }
    // Without the temperature channels the file is the 17-column format, temperatures left
    // out.
    meta.temperature_channels = None;
    let mut text = Vec::new();
    write_segments(&mut text, &meta, &segments).unwrap();
    let back = read_segments(text.as_slice()).unwrap();
    assert_eq!(back.metadata, meta);
    assert!(back.segments.iter().all(|s| s.temperature_v.is_empty()));
}

#[test]
fn temperature_cells_are_read_strictly() {
    let header = format!("{HEADER},t1_v,t2_v,t1_c_nominal,t2_c_nominal");
    let row = |t: &str| format!("0,fit,0,0,1,1,0,0,0,0,0,0.01,0.02,-9.81,1e-5,2e-5,3e-5,{t}");
    let file = |rows: &[&str]| {
        let mut text = format!("{header}\n");
        for (k, t) in rows.iter().enumerate() {
            // Distinct readings per row (no duplicates).
            text.push_str(&row(t).replacen("0.01", &format!("0.01{k}"), 1));
            text.push('\n');
        }
        text
    };
    let ok = read_segments(file(&["0.25,0.26,25,26", "0.251,0.261,,"]).as_bytes()).unwrap();
    assert_eq!(ok.segments[0].temperature_v, [[0.25, 0.26], [0.251, 0.261]]);
    assert_eq!(ok.segments[0].mean_temperature_v(), Some([0.2505, 0.2605]));
    let empty = read_segments(file(&[",,,", ",,,"]).as_bytes()).unwrap();
    assert!(empty.segments[0].temperature_v.is_empty());
    assert_eq!(empty.segments[0].mean_temperature_v(), None);
    for (rows, needle) in [
        (
            &["0.25,0.26,,", ",,,"][..],
            "line 2, column 18 (accelerometer temperature, V): segment 0 has temperatures on 1 of its 2 rows",
        ),
        (
            &["0.25,,,", "0.25,0.2,,"][..],
            "line 2, column 19 (gyro temperature, V): one temperature volts cell is empty",
        ),
        (
            &["0.25,warm,,", "0.25,0.2,,"][..],
            "line 2, column 19 (gyro temperature, V): \"warm\" is not a finite number",
        ),
        (
            &["0.25,0.2,NaN,", "0.25,0.2,,"][..],
            "column 20 (accelerometer temperature, nominal °C)",
        ),
    ] {
        let e = read_segments(file(rows).as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{e}");
    }
    // Temperature columns must come as a set, named after their channels.
    for bad in [
        format!("{HEADER},t1_v,t2_v"),
        format!("{HEADER},t1_v,t2_v,t2_c_nominal,t1_c_nominal"),
        format!("{HEADER},_v,t2_v,_c_nominal,t2_c_nominal"),
    ] {
        let e = read_segments(format!("{bad}\n").as_bytes())
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected the header line"), "{e}");
    }
}

/// Ids, uses and rates equal, samples bit for bit; orientations to rounding (the reader
/// re-orthonormalises the directions).
pub(crate) fn assert_same(a: &[SegmentRecording], b: &[SegmentRecording]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.spec.id, y.spec.id);
        assert_eq!(x.spec.use_, y.spec.use_);
        assert_eq!(
            x.spec.table_rate_block_rad_per_s,
            y.spec.table_rate_block_rad_per_s
        );
        assert!(
            (x.spec.c_block_from_ned.matrix() - y.spec.c_block_from_ned.matrix()).norm() < 1e-15,
            "segment {}",
            x.spec.id
        );
        assert_eq!(x.samples.len(), y.samples.len());
        for (p, q) in x.samples.iter().zip(&y.samples) {
            for k in 0..6 {
                assert_eq!(p[k].to_bits(), q[k].to_bits(), "segment {}", x.spec.id);
            }
        }
    }
}
