//! The noise recording streamed to storage (issue #9: a 24-hour recording in constant
//! memory): curves over a multi-chunk recording equal the in-memory analysis, a run that
//! ends early keeps its partial recording (marked partial, never analysed), recordings of
//! the single-blob schema migrate into chunks, and recordings beyond the former 10⁷-sample
//! limit are accepted.

use std::path::Path;

use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use strapcal::config::Config;
use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, Procedure, RunContext, calibrate};
use strapcal::storage::{RunStatus, Store};
use strapcal_procedures::allan::analyze;

fn rel(a: f64, b: f64) -> f64 {
    if a == b { 0.0 } else { ((a - b) / b).abs() }
}

/// A noise run of `duration_s` at 1 kHz on block seed 41 with `edit` applied.
async fn noise_run(
    store: &Store,
    duration_s: f64,
    edit: impl Fn(&mut strapcal_drivers::mock::BlockSpec),
) -> strapcal::station::RunReport {
    let mut spec = crate::support::block(41);
    spec.channels[0].drift_v_per_sqrt_s = 5e-6;
    edit(&mut spec);
    let mut station = crate::support::quick_config().station;
    station.noise.duration_s = duration_s;
    let config = Config::from_station(station).unwrap();
    let mut opened = crate::support::open(spec, MockTransport::Direct, &config).await;
    let run = RunContext {
        procedure: Procedure::Noise,
        ..RunContext::default()
    };
    calibrate(opened.board.as_mut(), &config, store, &run, &NoProgress)
        .await
        .unwrap()
}

#[tokio::test]
async fn curves_of_a_multi_chunk_recording_equal_the_in_memory_analysis() {
    // 150 s: 150 000 samples a channel in 10 chunks; the pass's cursors at m up to 32 768
    // (offsets to 98 304) cross several chunks.
    let (_dir, store) = crate::support::file_store().await;
    let report = noise_run(&store, 150.0, |_| {}).await;
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    let run_id = report.run_id.unwrap();
    let recorded = store.noise_recorded_channels(run_id).await.unwrap();
    assert_eq!(recorded.len(), 8);
    assert!(recorded.iter().all(|c| c.complete && c.chunks == 10));
    let recording = store.noise_recording(run_id).await.unwrap().unwrap();
    assert!(recording.complete);
    let stored = store.noise(run_id).await.unwrap();
    for (c, volts) in stored.iter().zip(&recording.volts) {
        assert_eq!(volts.len(), 150_000);
        let reference = analyze(volts.iter().copied(), 1000.0, "V", 0.95, 0).unwrap();
        for (got, want) in [
            (&c.allan, &reference.allan),
            (&c.hadamard, &reference.hadamard),
        ] {
            assert_eq!(got.len(), want.points.len(), "{}", c.channel);
            for (p, q) in got.iter().zip(&want.points) {
                assert_eq!((p.m, p.n_terms, p.edf), (q.m, q.n_terms, q.edf));
                for (a, b) in [(p.dev, q.dev), (p.ci_low, q.ci_low), (p.ci_high, q.ci_high)] {
                    // The in-memory f64 sums' own rounding (procedures allan_streaming).
                    assert!(rel(a, b) < 2e-12, "{} m {}: {a:e} vs {b:e}", c.channel, p.m);
                }
            }
        }
        // The terms (a least-squares fit of the points) within 1e-8 of their uncertainty:
        // a non-significant Q ± u amplifies the points' 1e-13 differences.
        let terms = reference.terms.unwrap();
        for t in &c.terms {
            let (_, want) = terms
                .named()
                .into_iter()
                .find(|(s, _)| *s == t.term)
                .unwrap();
            let want = want.unwrap();
            assert!(
                (t.value - want.value).abs() < 1e-8 * want.u,
                "{}: {t:?} vs {want:?}",
                c.channel
            );
            assert!(
                (t.u - want.u).abs() < 1e-8 * want.u,
                "{}: {t:?} vs {want:?}",
                c.channel
            );
            assert_eq!(t.significant, want.significant);
        }
    }
}

#[tokio::test]
async fn a_run_that_ends_early_keeps_its_partial_recording_unanalysed() {
    // Unplugged after 40 000 samples (50 settle, so at most 39 950 recorded; the read in
    // flight when the board goes away is lost on the link) of 60 000: on main the recording
    // lived in memory and was lost with the run.
    let (dir, store) = crate::support::file_store().await;
    let report = noise_run(&store, 60.0, |s| {
        s.faults.unplug_after_samples = Some(40_000)
    })
    .await;
    assert_ne!(report.status, RunStatus::Passed);
    let run_id = report.run_id.unwrap();
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.status, report.status);
    assert!(
        store.noise(run_id).await.unwrap().is_empty(),
        "never analysed"
    );
    let recording = store.noise_recording(run_id).await.unwrap().unwrap();
    assert!(!recording.complete);
    assert_eq!(recording.channels.len(), 8);
    let kept = recording.volts[0].len();
    assert!((39_000..=39_950).contains(&kept), "{kept} samples kept");
    assert!(recording.volts.iter().all(|v| v.len() == kept));
    // Exported on request, with a warning.
    store.close().await;
    let csv = dir.path().join("partial.csv");
    let out = crate::noise::strapcal()
        .args(["export", &run_id.to_string(), "--samples"])
        .arg(&csv)
        .arg("--db")
        .arg(dir.path().join("strapcal.db"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("partial"), "{stderr}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), kept + 1);
    let row: Vec<f64> = text
        .lines()
        .nth(kept)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let last: Vec<f64> = recording.volts.iter().map(|v| v[kept - 1]).collect();
    assert_eq!(row, last);
}

#[test]
fn recordings_beyond_ten_million_samples_are_accepted() {
    // 24 h at 1 kHz: 86.4 M samples a channel (main refused more than 10⁷).
    let mut station = crate::support::quick_config().station;
    station.noise.duration_s = 86_400.0;
    Config::from_station(station.clone()).expect("a 24-hour recording");
    station.noise.duration_s = 13.0 * 86_400.0;
    let e = Config::from_station(station).unwrap_err().to_string();
    assert!(e.contains("noise.duration_s"), "{e}");
}

/// A database at the schema before `20261216000200_noise_chunks.sql` (the migrations
/// before it, applied by sqlx from a copy), with one passed noise run of two channels whose
/// recordings are single blobs of 40 000 codes.
async fn old_schema_db(dir: &Path) -> (std::path::PathBuf, Vec<Vec<i32>>) {
    let old = dir.join("old-migrations");
    std::fs::create_dir(&old).unwrap();
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/migrations")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        if name.as_str() < "20261216000200" {
            std::fs::copy(&path, old.join(name)).unwrap();
        }
    }
    let db = dir.join("old.db");
    let pool = SqlitePoolOptions::new()
        .connect_with(
            SqliteConnectOptions::new()
                .filename(&db)
                .create_if_missing(true)
                .foreign_keys(true),
        )
        .await
        .unwrap();
    sqlx::migrate::Migrator::new(old.as_path())
        .await
        .unwrap()
        .run(&pool)
        .await
        .unwrap();
    let codes: Vec<Vec<i32>> = (0..2)
        .map(|c| {
            (0..40_000)
                .map(|i| (i * 7919 + c * 31) % 20_001 - 10_000)
                .collect()
        })
        .collect();
    let setup = [
        "INSERT INTO devices VALUES ('OLD-1', '2026-12-12T00:00:00Z', '1.0', '[\"ax\",\"ay\"]', \
         24, 10.0, '2026-12-12T00:00:00Z')",
        "INSERT INTO runs (id, serial, procedure, started_at, ended_at, status, station_id, \
         operator, config_toml, reference_instrument, reference_certificate, \
         reference_value_v, reference_u_v, software_version, board) VALUES (7, 'OLD-1', \
         'noise', '2026-12-12T00:00:00Z', '2026-12-12T00:01:00Z', 'passed', 'st', 'op', '', \
         'ref', 'cert', 5.0, 1e-6, '0.1', 'mock')",
    ];
    for sql in setup {
        sqlx::query(sql).execute(&pool).await.unwrap();
    }
    for (c, codes) in codes.iter().enumerate() {
        let blob: Vec<u8> = codes.iter().flat_map(|x| x.to_le_bytes()).collect();
        sqlx::query(
            "INSERT INTO noise_channels VALUES (7, ?, ?, 'zero', 1000.0, 40000, ?, ?, \
             '[1,2,3,4,5]')",
        )
        .bind(c as i64)
        .bind(["ax", "ay"][c])
        .bind(10.0 / 8_388_608.0)
        .bind(blob)
        .execute(&pool)
        .await
        .unwrap();
        sqlx::query(
            "INSERT INTO noise_curve_points VALUES (7, ?, 'allan', 1, 0.001, 2e-6, 1.9e-6, \
             2.1e-6, 39999, 39000.5, 0.95)",
        )
        .bind(c as i64)
        .execute(&pool)
        .await
        .unwrap();
        sqlx::query("INSERT INTO noise_terms VALUES (7, ?, 'N', 6e-8, 1e-9, 'V/√Hz', 1)")
            .bind(c as i64)
            .execute(&pool)
            .await
            .unwrap();
    }
    pool.close().await;
    (db, codes)
}

#[tokio::test]
async fn single_blob_recordings_migrate_into_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let (db, codes) = old_schema_db(dir.path()).await;
    let store = Store::open(&db).await.expect("the migration applies");
    let recorded = store.noise_recorded_channels(7).await.unwrap();
    assert_eq!(recorded.len(), 2);
    for (c, want) in recorded.iter().zip(&codes) {
        assert_eq!((c.samples, c.chunks, c.chunk_samples), (40_000, 3, 16_384));
        assert!(c.complete, "an analysed recording stays complete");
        let mut got = Vec::new();
        for seq in 0..3 {
            got.extend(store.noise_chunk(7, c, seq).await.unwrap());
        }
        assert_eq!(&got, want, "channel {}", c.channel);
    }
    let recording = store.noise_recording(7).await.unwrap().unwrap();
    assert_eq!(recording.channels, ["ax", "ay"]);
    assert_eq!(
        recording.volts[1][39_999],
        f64::from(codes[1][39_999]) * 10.0 / 8_388_608.0
    );
    // The analysis survives the table rebuild.
    let noise = store.noise(7).await.unwrap();
    assert_eq!(noise.len(), 2);
    assert_eq!(noise[0].samples, 40_000);
    assert_eq!(noise[0].allan.len(), 1);
    assert_eq!(noise[0].allan[0].edf, 39000.5);
    assert_eq!(noise[1].terms[0].term, "N");
    assert_eq!(noise[1].model_coefficients, Some([1.0, 2.0, 3.0, 4.0, 5.0]));
    store.close().await;
    // Foreign keys now name the rebuilt tables, and nothing dangles.
    let pool = SqlitePoolOptions::new()
        .connect_with(SqliteConnectOptions::new().filename(&db))
        .await
        .unwrap();
    let dangling: Vec<(String, i64, String, i64)> = sqlx::query_as("PRAGMA foreign_key_check")
        .fetch_all(&pool)
        .await
        .unwrap();
    assert!(dangling.is_empty(), "{dangling:?}");
    let schema: Vec<(String,)> =
        sqlx::query_as("SELECT sql FROM sqlite_master WHERE sql IS NOT NULL")
            .fetch_all(&pool)
            .await
            .unwrap();
    assert!(
        schema.iter().all(|(sql,)| !sql.contains("_new")),
        "{schema:?}"
    );
    // Append-only.
    let e = sqlx::query("DELETE FROM noise_chunks")
        .execute(&pool)
        .await
        .unwrap_err();
    assert!(e.to_string().contains("append-only"), "{e}");
}
