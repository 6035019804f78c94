//! `strapcal fit` refuses physically impossible or duplicated input (issue #9 part 6):
//! unit errors, swapped up/down, a table rate in °/s, mistyped metadata, `--noise residuals`
//! with too few degrees of freedom, copied segments and rows; fit errors name the segment
//! and its lines. And it never refuses the simulated block (within its datasheet limits)
//! over many seeds. Synthetic data: seed 2026 of `sensor_csv.rs`; simulated blocks: seeds
//! 1…12, named in messages.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use strapcal::sensor_csv::SegmentRecording;
use strapcal_procedures::sensor::segments::SegmentSpec;

use crate::noise::strapcal;
use crate::sensor_csv::{fit, synthetic_segments, truth, write_csv};

const SEED: u64 = 2026;

/// Exit code and stderr of `strapcal fit ARGS --input FILE`.
fn fit_err(args: &[&str], input: &Path) -> (Option<i32>, String) {
    let out = fit(args, input);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The synthetic segments of seed 2026 with `edit` applied, written to `name`.
fn edited(dir: &Path, name: &str, edit: impl Fn(&mut Vec<SegmentRecording>)) -> PathBuf {
    let mut segments = synthetic_segments(&truth(), SEED);
    edit(&mut segments);
    let path = dir.join(name);
    write_csv(&path, &segments);
    path
}

/// Asserts exit 1 with every needle in stderr, then exit 0 with a warning under --force.
fn refused_unless_forced(triad: &str, path: &Path, needles: &[&str]) {
    let (code, stderr) = fit_err(&[triad], path);
    assert_eq!(code, Some(1), "{triad} {}: {stderr}", path.display());
    for n in needles {
        assert!(stderr.contains(n), "{n:?} not in {stderr}");
    }
    let (code, stderr) = fit_err(&[triad, "--force"], path);
    assert_eq!(code, Some(0), "--force: {stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains(needles[0]),
        "{stderr}"
    );
}

#[test]
fn fit_refuses_unit_errors_and_swapped_axes_naming_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    let g0 = 9.80665;
    // Specific force in g (the issue: scale error −898 061 ppm, exit 0).
    let path = edited(dir.path(), "in_g.csv", |s| {
        for seg in s {
            for x in &mut seg.samples {
                for v in &mut x[..3] {
                    *v /= g0;
                }
            }
        }
    });
    refused_unless_forced(
        "accel",
        &path,
        &[
            "specific force in g instead of m/s²?",
            "segment 10 (lines 6–405)",
            "|f| = 1.00 m/s² vs local g 9.81",
        ],
    );
    // Rates in °/s (the issue: +5628 %).
    let path = edited(dir.path(), "deg_s.csv", |s| {
        for seg in s {
            for x in &mut seg.samples {
                for v in &mut x[3..] {
                    *v = v.to_degrees();
                }
            }
        }
    });
    refused_unless_forced(
        "gyro",
        &path,
        &["°/s instead of rad/s?", "segment 10 (lines 6–405)"],
    );
    // Up and down swapped: |f| ≈ g everywhere, so only the direction tells (S ≈ −I).
    let path = edited(dir.path(), "flipped.csv", |s| {
        for seg in s {
            let (down, north) = (seg.spec.down_block(), seg.spec.north_block());
            seg.spec.c_block_from_ned =
                SegmentSpec::orientation_from_down_north(&-down, &north, 0).unwrap();
        }
    });
    refused_unless_forced(
        "accel",
        &path,
        &[
            "up and down swapped? (S ≈ −I)",
            "from the expected up direction",
        ],
    );
    // The table rate column in °/s (the issue: χ² 150, exit 0).
    let path = edited(dir.path(), "table_deg.csv", |s| {
        for seg in s {
            seg.spec.table_rate_block_rad_per_s =
                seg.spec.table_rate_block_rad_per_s.map(f64::to_degrees);
        }
    });
    refused_unless_forced(
        "gyro",
        &path,
        &["table rate in °/s?", "segment 28 (lines 2406–2805)"],
    );
}

#[test]
fn fit_refuses_a_chi_squared_far_above_its_degrees_of_freedom() {
    let dir = tempfile::tempdir().unwrap();
    // One fit position 20 mg off on x: inside the per-segment tolerance (≈ 60 mg), but the
    // fit's residuals are then ~200 u with 2 degrees of freedom.
    let path = edited(dir.path(), "offset.csv", |s| {
        for x in &mut s[1].samples {
            x[0] += 0.2;
        }
    });
    refused_unless_forced(
        "accel",
        &path,
        &[
            "accelerometer fit: axis x: χ² = ",
            "at 2 degrees of freedom",
        ],
    );
    // --noise residuals takes the residuals as the noise: no χ² test, but 2 d.o.f. are too
    // few (the issue: accepted, coverage 0.77–0.87).
    let (code, stderr) = fit_err(&["accel", "--noise", "residuals"], &path);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("--noise residuals needs at least 10 degrees of freedom")
            && stderr.contains("has 2"),
        "{stderr}"
    );
    // The gyro fit has 18 fit segments, 7 parameters per axis: 11 ≥ 10.
    let clean = edited(dir.path(), "clean.csv", |_| {});
    let (code, stderr) = fit_err(&["gyro", "--noise", "residuals"], &clean);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");
}

#[test]
fn fit_refuses_mistyped_metadata_naming_the_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let clean = edited(dir.path(), "clean.csv", |_| {});
    let text = std::fs::read_to_string(&clean).unwrap();
    // (file, inserted after the title line, the line of the error, what it says)
    for (name, inserted, line, message) in [
        (
            "gravity.csv",
            "# gravity = 9.81",
            "line 2",
            "unknown metadata key \"gravity\"",
        ),
        (
            "colon.csv",
            "# latitude_deg: 45",
            "line 2",
            "malformed metadata line \"latitude_deg: 45\"",
        ),
        // The writer's own `# latitude_deg` is on line 4 now.
        (
            "twice.csv",
            "# latitude_deg = 45",
            "line 4",
            "metadata key latitude_deg given again (first on line 2)",
        ),
        (
            "empty.csv",
            "# height_m =",
            "line 2",
            "metadata height_m has no value",
        ),
    ] {
        let path = dir.path().join(name);
        let (title, rest) = text.split_once('\n').unwrap();
        std::fs::write(&path, format!("{title}\n{inserted}\n{rest}")).unwrap();
        for triad in ["accel", "gyro"] {
            let (code, stderr) = fit_err(&[triad, "--force"], &path);
            assert_eq!(code, Some(1), "{name}: {stderr}");
            let expected = format!("{name}: {line}: {message}");
            assert!(
                stderr.contains(&expected),
                "{name}: {expected:?} not in {stderr}"
            );
        }
    }
    // Free-text comments stay comments.
    let path = dir.path().join("free.csv");
    std::fs::write(
        &path,
        format!("# recorded by Ada on the north pier\n{text}"),
    )
    .unwrap();
    let (code, stderr) = fit_err(&["accel"], &path);
    assert_eq!(code, Some(0), "{stderr}");
}

#[test]
fn fit_refuses_duplicated_segments_and_rows() {
    let dir = tempfile::tempdir().unwrap();
    // A fit segment copied under a new id (the issue: accepted, u shrinks).
    let path = edited(dir.path(), "copy.csv", |s| {
        let mut copy = s[2].clone();
        copy.spec.id = 999;
        s.push(copy);
    });
    let (code, stderr) = fit_err(&["accel", "--force"], &path);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("segment 999: lines")
            && stderr.contains("(segment 16)")
            && stderr.contains("segment 16 copied under a new id?"),
        "{stderr}"
    );
    // Every row of a segment doubled.
    let path = edited(dir.path(), "doubled.csv", |s| {
        s[0].samples = s[0].samples.iter().flat_map(|x| [*x, *x]).collect();
    });
    let (code, stderr) = fit_err(&["gyro"], &path);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("line 7: segment 10: 400 of its 800 rows repeat the row before them")
            && stderr.contains("duplicated rows?"),
        "{stderr}"
    );
    // A block of 50 rows pasted again at the end of its segment.
    let path = edited(dir.path(), "pasted.csv", |s| {
        let block: Vec<[f64; 6]> = s[3].samples[100..150].to_vec();
        s[3].samples.extend(block);
    });
    let (code, stderr) = fit_err(&["accel"], &path);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("segment 19: lines") && stderr.contains("duplicated rows?"),
        "{stderr}"
    );
}

#[test]
fn fit_errors_name_the_segment_id_and_lines() {
    let dir = tempfile::tempdir().unwrap();
    // A plausible static fit segment of two equal samples: zero uncertainty (was
    // "accelerometer position #6: invalid uncertainty …").
    let path = edited(dir.path(), "zero_u.csv", |s| {
        let mut seg = s[0].clone();
        seg.spec.id = 777;
        seg.samples = vec![seg.samples[0]; 2];
        s.insert(6, seg);
    });
    let (code, stderr) = fit_err(&["accel"], &path);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("segment 777 (lines 2406–2407) (accelerometer position)")
            && stderr.contains("uncertainty"),
        "{stderr}"
    );
    assert!(!stderr.contains('#'), "{stderr}");
    // A rate segment whose table axis is not vertical (was "gyro rate segment #1").
    let path = edited(dir.path(), "tilted.csv", |s| {
        let rate = &mut s[7].spec.table_rate_block_rad_per_s;
        *rate = Vector3::new(rate.z, rate.x, rate.y);
    });
    let (code, stderr) = fit_err(&["gyro", "--force"], &path);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("segment 31 (lines 2806–3205) (gyro rate segment): invalid table rate"),
        "{stderr}"
    );
}

/// The quick station configuration of `sensors_cli.rs`.
fn write_config(dir: &Path) -> PathBuf {
    let path = dir.join("station.toml");
    std::fs::write(
        &path,
        "[channels]\nstages = 3\npilot_cycles = 5\ntarget_offset_u_v = 1e-6\nmax_cycles = 40\n\
         [sensors]\ndwell_s = 0.5\nrates_deg_s = [10.0, 30.0]\nverify_rates_deg_s = [20.0]\n",
    )
    .unwrap();
    path
}

/// A real block within its datasheet limits is never refused: 12 simulated blocks (seeds
/// 1…12, each its own errors within the A-30/DNG-15 limits and its own noise), calibrated
/// through the pty, exported, fitted offline. The χ² test alone refuses a good axis with
/// P = 1e-6, so 12 × 6 axes leave < 1e-4 chance of a false failure.
#[test]
fn fit_never_refuses_simulated_blocks_within_their_limits() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path());
    for seed in 1..=12u64 {
        let db = dir.path().join(format!("s{seed}.db"));
        let csv = dir.path().join(format!("s{seed}.csv"));
        let out = strapcal()
            .args(["calibrate", "--mock", "--serial", &format!("SB-PL-{seed}")])
            .args(["--seed", &seed.to_string(), "--procedure", "full"])
            .args(["--rig", "sim", "--quiet", "--config"])
            .arg(&config)
            .arg("--db")
            .arg(&db)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "seed {seed}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = strapcal()
            .args(["export", "1", "--samples"])
            .arg(&csv)
            .arg("--db")
            .arg(&db)
            .output()
            .unwrap();
        assert!(out.status.success(), "seed {seed}: export");
        for args in [
            vec!["accel"],
            vec!["gyro"],
            vec!["gyro", "--g-sensitivity", "per-axis"],
            vec!["gyro", "--noise", "residuals"],
        ] {
            let (code, stderr) = fit_err(&args, &csv);
            assert_eq!(code, Some(0), "seed {seed}, {args:?}: {stderr}");
            assert!(
                !stderr.contains("warning"),
                "seed {seed}, {args:?}: {stderr}"
            );
        }
    }
}
