//! Recorded sensor segments in storage (append-only) and `strapcal export RUN --samples` of
//! a sensor run, read back with the sensor-CSV reader and fitted.

use strapcal::sensor_csv::{CsvMetadata, SegmentRecording, read_segments};
use strapcal::storage::{RunOutcome, RunStatus, StorageError, Store};

use crate::fixtures::{device, new_run};
use crate::noise::strapcal;
use crate::sensor_csv::{assert_same, fit, json_of, num, synthetic_segments, truth};

async fn sensor_run(store: &Store, config_toml: &str) -> (i64, Vec<SegmentRecording>) {
    store.upsert_device(&device("SB-SEG-1")).await.unwrap();
    let mut run = new_run("SB-SEG-1", "ada");
    run.procedure = "sensors".into();
    run.config_toml = config_toml.into();
    let run_id = store.begin_run(&run).await.unwrap();
    let segments = synthetic_segments(&truth(), 5);
    store.add_sensor_segments(run_id, &segments).await.unwrap();
    (run_id, segments)
}

#[tokio::test]
async fn sensor_segments_are_stored_append_only() {
    let (dir, store) = crate::support::file_store().await;
    let (run_id, segments) = sensor_run(&store, "").await;
    let back = store.sensor_segments(run_id).await.unwrap();
    // Ordered by segment id (they were given in that order) and unchanged.
    assert_same(&back, &segments);
    assert!(store.sensor_segments(run_id + 1).await.unwrap().is_empty());

    // Refusals name the run and segment and store nothing.
    let mut bad = segments[..2].to_vec();
    bad[0].spec.id = 1000;
    bad[1].spec.id = 1001;
    bad[1].samples[3][2] = f64::NAN;
    let err = store.add_sensor_segments(run_id, &bad).await.unwrap_err();
    assert!(matches!(err, StorageError::InvalidRecord { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("segment 1001 of run") && text.contains("sample 3"),
        "{text}"
    );
    bad[1].samples.truncate(1);
    let text = store
        .add_sensor_segments(run_id, &bad)
        .await
        .unwrap_err()
        .to_string();
    assert!(text.contains("1 sample(s)"), "{text}");
    // A duplicate id is refused in the transaction: the other segment is not kept either.
    let dup = vec![bad[0].clone(), segments[0].clone()];
    assert!(store.add_sensor_segments(run_id, &dup).await.is_err());
    assert_eq!(
        store.sensor_segments(run_id).await.unwrap().len(),
        segments.len()
    );

    store
        .finish_run(run_id, RunOutcome::Measured)
        .await
        .unwrap();
    let err = store
        .add_sensor_segments(run_id, &[bad[0].clone()])
        .await
        .unwrap_err();
    assert!(matches!(err, StorageError::RunNotRunning { .. }), "{err}");
    let err = store.add_sensor_segments(999, &segments).await.unwrap_err();
    assert!(
        matches!(err, StorageError::UnknownRun { run_id: 999 }),
        "{err}"
    );

    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(dir.path().join("strapcal.db"))
        .foreign_keys(true);
    let raw = sqlx::SqlitePool::connect_with(options).await.unwrap();
    for sql in [
        "UPDATE sensor_segments SET down_x = 0",
        "UPDATE sensor_segments SET data = x'00'",
        "DELETE FROM sensor_segments",
    ] {
        let message = sqlx::query(sql)
            .execute(&raw)
            .await
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(message.contains("append-only"), "{sql}: {message:?}");
    }
    // Bypassing the API: no insert into a finished run.
    let message = sqlx::query(
        "INSERT INTO sensor_segments VALUES (?, 5000, 'fit', 0, 0, 1, 1, 0, 0, 0, 0, 0, 2, zeroblob(96), NULL)",
    )
    .bind(run_id)
    .execute(&raw)
    .await
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(
        message.contains("only while their run is running"),
        "{message:?}"
    );
    raw.close().await;
    assert_same(&store.sensor_segments(run_id).await.unwrap(), &segments);
    assert_eq!(
        store.run_detail(run_id).await.unwrap().unwrap().run.status,
        RunStatus::Passed
    );
}

#[tokio::test]
async fn export_writes_the_sensor_csv_of_a_run() {
    let (dir, store) = crate::support::file_store().await;
    let config = "[station]\nid = \"station-1\"\n\n[sensors]\nlatitude_deg = 48.15\nheight_m = 520\ngravity_mps2 = 9.8085\n";
    let (run_id, segments) = sensor_run(&store, config).await;
    store
        .finish_run(run_id, RunOutcome::Measured)
        .await
        .unwrap();
    // A run without samples.
    store.upsert_device(&device("SB-SEG-2")).await.unwrap();
    let empty = store.begin_run(&new_run("SB-SEG-2", "ada")).await.unwrap();
    store.close().await;
    let db = dir.path().join("strapcal.db");
    let csv = dir.path().join("out.csv");
    let export = |run: i64| {
        strapcal()
            .args(["export", &run.to_string(), "--samples"])
            .arg(&csv)
            .arg("--db")
            .arg(&db)
            .output()
            .unwrap()
    };
    let out = export(run_id);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = std::fs::File::open(&csv).unwrap();
    let back = read_segments(std::io::BufReader::new(file)).unwrap();
    assert_same(&back.segments, &segments);
    assert_eq!(
        back.metadata,
        CsvMetadata {
            serial: Some("SB-SEG-1".into()),
            run_id: Some(run_id),
            latitude_deg: Some(48.15),
            height_m: Some(520.0),
            gravity_mps2: Some(9.8085),
            // The stored configuration of this run names only the site.
            sample_rate_hz: None,
            dwell_samples: None,
            table_rate_u_ppm: None,
            // No [thermal] section: the default temperature channels and transfer.
            temperature_channels: Some(["t1".into(), "t2".into()]),
            temperature_v_per_c: Some(0.01),
            temperature_offset_v: Some(0.0),
        }
    );
    // The export fits like the original (the metadata gives the site).
    let json = json_of(&fit(&["gyro", "--format", "json"], &csv));
    assert_eq!(num(&json["gyro"]["latitude_deg"]), 48.15);

    for run in [empty, 999] {
        let out = export(run);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!("run {run}")) && stderr.contains("no recorded samples"),
            "{stderr}"
        );
    }
}
