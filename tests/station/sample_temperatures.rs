//! The temperatures recorded with every sensor sample (issue 13, point 6): a sensor run on
//! the simulated block stores the nominal volts of the two temperature channels per sample,
//! `strapcal export RUN --samples` writes them (`t1_v`, `t2_v`, `t1_c_nominal`,
//! `t2_c_nominal`), and a run stored before temperatures were recorded still exports, its
//! temperature cells empty.

use std::path::Path;

use strapcal::config::Config;
use strapcal::selector::{MockTransport, RigChoice};
use strapcal::sensor_csv::read_segments;
use strapcal::station::boards::open_mock_with_rig;
use strapcal::station::{NoProgress, Procedure, RunContext, calibrate_with_rig};
use strapcal::storage::{RunOutcome, RunStatus};
use strapcal_drivers::mock::{BlockSpec, Pacing};
use strapcal_drivers::rig::Rig;

use crate::fixtures::{device, new_run};
use crate::noise::strapcal;
use crate::sensor_csv::{synthetic_segments, truth};
use crate::support::quick_config;

/// `strapcal export RUN --samples` into `dir/name`: the CSV's text.
fn export(db: &Path, run_id: i64, dir: &Path, name: &str) -> String {
    let csv = dir.join(name);
    let out = strapcal()
        .args(["export", &run_id.to_string(), "--samples"])
        .arg(&csv)
        .arg("--db")
        .arg(db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read_to_string(&csv).unwrap()
}

/// The header cells and the rows of a sensor CSV's text.
fn table(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let body: String = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    let mut reader = csv::Reader::from_reader(body.as_bytes());
    let header = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_owned)
        .collect();
    let rows = reader
        .records()
        .map(|r| r.unwrap().iter().map(str::to_owned).collect())
        .collect();
    (header, rows)
}

const TEMPERATURE_HEADER: [&str; 4] = ["t1_v", "t2_v", "t1_c_nominal", "t2_c_nominal"];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sensor_run_records_and_exports_the_block_temperatures() {
    let (dir, store) = crate::support::file_store().await;
    let mut station = quick_config().station;
    station.sensors.dwell_s = 1.0;
    let config = Config::from_station(station).unwrap();
    // A block with thermal behaviour at 31 °C (no chamber: its air stays there).
    let mut spec: BlockSpec = crate::support::block(7).with_random_thermal(7);
    spec.environment.temperature_c = 31.0;
    let mut opened = open_mock_with_rig(
        spec,
        MockTransport::Direct,
        &config,
        Pacing::Simulated,
        &RigChoice::Sim,
    )
    .await
    .unwrap();
    let report = calibrate_with_rig(
        opened.board.as_mut(),
        opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
        &config,
        &store,
        &RunContext {
            procedure: Procedure::Full,
            ..RunContext::default()
        },
        &NoProgress,
    )
    .await
    .unwrap();
    // Measured to the end (away from its t0, the random thermal block may be out of its
    // datasheet limits and fail verification: its samples are stored either way).
    assert!(
        matches!(report.status, RunStatus::Passed | RunStatus::Failed),
        "{:?}: {:?}",
        report.status,
        report.reason
    );
    let run_id = report.run_id.unwrap();

    // Stored: one temperature pair per sample, nominal volts of ~31 °C (+ self-heating).
    let segments = store.sensor_segments(run_id).await.unwrap();
    assert!(!segments.is_empty());
    for s in &segments {
        assert_eq!(
            s.temperature_v.len(),
            s.samples.len(),
            "segment {}",
            s.spec.id
        );
        let [a, g] = s.mean_temperature_v().unwrap();
        for v in [a, g] {
            // 0.01 V/°C, 0 V at 0 °C (the simulated sensor and the default transfer).
            assert!(
                (v / 0.01 - 31.0).abs() < 5.0,
                "segment {}: {v} V",
                s.spec.id
            );
        }
    }
    store.close().await;

    let db = dir.path().join("strapcal.db");
    let text = export(&db, run_id, dir.path(), "run.csv");
    assert!(text.contains("# temperature_v_per_c = 0.01"), "{text:.600}");
    let (header, rows) = table(&text);
    assert_eq!(header.len(), 21, "{header:?}");
    assert_eq!(&header[17..], TEMPERATURE_HEADER);
    let total: usize = segments.iter().map(|s| s.samples.len()).sum();
    assert_eq!(rows.len(), total);
    for row in &rows {
        let cells: Vec<f64> = row[17..].iter().map(|c| c.parse().unwrap()).collect();
        for (v, c) in [(cells[0], cells[2]), (cells[1], cells[3])] {
            assert!((c - 31.0).abs() < 5.0, "nominal {c} °C: {row:?}");
            assert!((c - v / 0.01).abs() < 1e-9 * c.abs(), "{row:?}");
        }
    }
    // The export reads back (temperatures bit for bit) and still fits offline.
    let back = read_segments(text.as_bytes()).unwrap();
    assert_eq!(
        back.metadata.temperature_channels,
        Some(["t1".to_owned(), "t2".to_owned()])
    );
    for (a, b) in back.segments.iter().zip(&segments) {
        assert_eq!(a.temperature_v, b.temperature_v);
        assert_eq!(a.samples, b.samples);
    }
    let out = strapcal()
        .args(["fit", "accel", "--input"])
        .arg(dir.path().join("run.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[tokio::test]
async fn a_run_stored_without_temperatures_exports_with_empty_temperature_cells() {
    let (dir, store) = crate::support::file_store().await;
    store.upsert_device(&device("SB-OLD-1")).await.unwrap();
    let mut run = new_run("SB-OLD-1", "ada");
    run.procedure = "sensors".into();
    // Channels named otherwise: the columns follow the stored configuration.
    run.config_toml = "[sensors]\nlatitude_deg = 48.15\nheight_m = 520\n\
                       [thermal]\naccel_temperature_channel = \"ta\"\n\
                       gyro_temperature_channel = \"tg\"\nsensor_v_per_c = 0.02\n"
        .into();
    let run_id = store.begin_run(&run).await.unwrap();
    let segments = synthetic_segments(&truth(), 5);
    let db = dir.path().join("strapcal.db");
    // The rows as the code before the temperatures column wrote them.
    let raw = sqlx::SqlitePool::connect_with(
        sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&db)
            .foreign_keys(true),
    )
    .await
    .unwrap();
    for s in &segments {
        let (down, north, rate) = (
            s.spec.down_block(),
            s.spec.north_block(),
            s.spec.table_rate_block_rad_per_s,
        );
        let blob: Vec<u8> = s
            .samples
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        sqlx::query(
            "INSERT INTO sensor_segments (run_id, segment, use, down_x, down_y, down_z,
                                          north_x, north_y, north_z, rate_x, rate_y, rate_z,
                                          samples, data)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(run_id)
        .bind(i64::from(s.spec.id))
        .bind(s.spec.use_.as_str())
        .bind(down.x)
        .bind(down.y)
        .bind(down.z)
        .bind(north.x)
        .bind(north.y)
        .bind(north.z)
        .bind(rate.x)
        .bind(rate.y)
        .bind(rate.z)
        .bind(s.samples.len() as i64)
        .bind(blob)
        .execute(&raw)
        .await
        .unwrap();
    }
    raw.close().await;
    store
        .finish_run(run_id, RunOutcome::Measured)
        .await
        .unwrap();
    let back = store.sensor_segments(run_id).await.unwrap();
    assert!(back.iter().all(|s| s.temperature_v.is_empty()));
    assert!(back.iter().all(|s| s.mean_temperature_v().is_none()));
    store.close().await;

    let text = export(&db, run_id, dir.path(), "old.csv");
    let (header, rows) = table(&text);
    assert_eq!(
        &header[17..],
        ["ta_v", "tg_v", "ta_c_nominal", "tg_c_nominal"]
    );
    assert!(!rows.is_empty());
    assert!(
        rows.iter()
            .all(|r| r.len() == 21 && r[17..].iter().all(String::is_empty)),
        "{:?}",
        rows[0]
    );
    assert!(text.contains("# temperature_v_per_c = 0.02"));
    // It reads back with no temperatures and fits.
    let csv = read_segments(text.as_bytes()).unwrap();
    assert!(csv.segments.iter().all(|s| s.temperature_v.is_empty()));
    let out = strapcal()
        .args(["fit", "gyro", "--input"])
        .arg(dir.path().join("old.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
