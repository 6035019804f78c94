//! Accelerometer and gyro sets in the station database and on the HTTP server: realistic
//! estimates (the procedures' fits on exact synthetic segments), stored with a `full`-style
//! run on a real SQLite file.

use nalgebra::{Matrix3, Rotation3, Vector3};
use strapcal::storage::{
    AccelerometerEstimateView, GyroEstimateView, NewSensorSet, ResidualView, RunOutcome, RunStatus,
    SensorSetView, StorageError, Store,
};
use strapcal_procedures::sensor::segments::{
    SegmentMean, SegmentSpec, SegmentUse, accel_observations, accel_residual, gyro_observations,
    gyro_residual, true_rate_rad_per_s, true_specific_force_m_per_s2,
};
use strapcal_procedures::sensor::{
    AccelFitConfig, AccelModel, GSensitivityModel, GyroFitConfig, NoiseSource, Site,
    fit_accelerometers, fit_gyros, orientation_from_gravity_dir, rate_table_segments,
    six_positions,
};

use crate::fixtures::{coefficient_set, device, new_run, serial};
use crate::http::Server;

const SERIAL: &str = "SB-IMU-1";

/// The accelerometer and gyro estimates of a block whose biases are shifted by `shift`
/// (m/s² and rad/s × 1e-3), fitted on six positions and two rate-table rates, with one tilted
/// verification position.
fn estimates(shift: f64) -> (AccelerometerEstimateView, GyroEstimateView) {
    let site = Site::default();
    let g = site.gravity_m_per_s2().unwrap();
    let s = Matrix3::new(
        1.0001, 2e-4, -3e-4, 1e-4, 0.9999, 5e-4, -2e-4, 1e-4, 1.00005,
    );
    let b = Vector3::new(0.01 + shift, -0.02, 0.005);
    let m = Matrix3::new(1.05, 1e-3, 0.0, -1e-3, 0.97, 2e-4, 0.0, 3e-4, 1.01);
    let bg = Vector3::new(1e-5 + shift * 1e-3, -2e-5, 3e-6);
    let gs = Matrix3::from_diagonal(&Vector3::new(1e-6, -2e-6, 5e-7));
    let mut segments: Vec<SegmentMean> = Vec::new();
    let mut push = |c: Rotation3<f64>, rate: Vector3<f64>, use_| {
        let spec = SegmentSpec {
            id: segments.len() as u32,
            use_,
            c_block_from_ned: c,
            table_rate_block_rad_per_s: rate,
        };
        let a = true_specific_force_m_per_s2(&spec, g);
        let w = true_rate_rad_per_s(&spec, &site);
        segments.push(SegmentMean {
            spec,
            samples: 100,
            mean_specific_force_m_per_s2: s * a + b,
            sd_specific_force_m_per_s2: Vector3::repeat(1e-4),
            mean_rate_rad_per_s: m * w + bg + gs * a,
            sd_rate_rad_per_s: Vector3::repeat(1e-4),
            u_floor_specific_force_m_per_s2: Vector3::zeros(),
            u_floor_rate_rad_per_s: Vector3::zeros(),
            u_turns_rate_rad_per_s: Vector3::zeros(),
        });
    };
    for c in six_positions() {
        push(c, Vector3::zeros(), SegmentUse::Fit);
    }
    for r in rate_table_segments(&[0.2, 0.5]) {
        let c = orientation_from_gravity_dir(&r.gravity_dir_block, 0.0).unwrap();
        push(c, r.table_rate_block_rad_per_s, SegmentUse::Fit);
    }
    let tilted = orientation_from_gravity_dir(&Vector3::repeat(1.0).normalize(), 0.3).unwrap();
    push(tilted, Vector3::zeros(), SegmentUse::Verify);

    let accel = fit_accelerometers(
        &accel_observations(&segments, SegmentUse::Fit),
        &AccelFitConfig {
            gravity_m_per_s2: g,
            model: AccelModel::Linear,
            noise: NoiseSource::Given,
        },
    )
    .unwrap();
    let (statics, rates) = gyro_observations(&segments, SegmentUse::Fit);
    let gyro = fit_gyros(
        &statics,
        &rates,
        &GyroFitConfig {
            site,
            g_sensitivity: GSensitivityModel::Full,
            noise: NoiseSource::Given,
        },
    )
    .unwrap();
    let accel_residuals = segments
        .iter()
        .filter(|seg| seg.spec.is_static())
        .map(|seg| {
            let r = accel_residual(&accel, seg, g);
            ResidualView::new(&r, seg.spec.use_, "m/s²")
        })
        .collect();
    let gyro_residuals = segments
        .iter()
        .map(|seg| {
            let r = gyro_residual(&gyro, seg, &site, g);
            ResidualView::new(&r, seg.spec.use_, "rad/s")
        })
        .collect();
    (
        AccelerometerEstimateView::new(&accel, g, accel_residuals),
        GyroEstimateView::new(&gyro, &site, gyro_residuals),
    )
}

fn sensors(shift: f64) -> Vec<NewSensorSet> {
    let (accel, gyro) = estimates(shift);
    vec![NewSensorSet::Accelerometer(accel), NewSensorSet::Gyro(gyro)]
}

/// A passed `full` run: channel set (offsets `offset_v`) and both sensor sets.
async fn full_run(store: &Store, offset_v: f64, shift: f64) -> i64 {
    store.upsert_device(&device(SERIAL)).await.unwrap();
    let mut run = new_run(SERIAL, "ada");
    run.procedure = "full".into();
    let run_id = store.begin_run(&run).await.unwrap();
    let outcome = RunOutcome::PassedSensors {
        channel: Some(coefficient_set(offset_v, 1.00001)),
        sensors: sensors(shift),
    };
    let set_id = store.finish_run(run_id, outcome).await.unwrap();
    assert!(set_id.is_some(), "the channel set's id is returned");
    run_id
}

async fn raw_pool(path: &std::path::Path) -> sqlx::SqlitePool {
    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(path)
        .foreign_keys(true);
    sqlx::SqlitePool::connect_with(options).await.unwrap()
}

async fn count(pool: &sqlx::SqlitePool, table: &str) -> i64 {
    sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
        .fetch_one(pool)
        .await
        .unwrap()
}

#[tokio::test]
async fn full_run_round_trips_through_a_reopened_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("station.db");
    let run_id = {
        let store = Store::open(&path).await.unwrap();
        let run_id = full_run(&store, 1e-4, 0.0).await;
        store.close().await;
        run_id
    };
    let store = Store::open(&path).await.unwrap();
    let (accel, gyro) = estimates(0.0);
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.status, RunStatus::Passed);
    assert_eq!(detail.run.sensor_sets, ["accelerometer", "gyro"]);
    assert!(detail.run.is_current);
    let ended_at = detail.run.ended_at.clone().unwrap();

    let (a, g) = store.current_sensor_sets(&serial(SERIAL)).await.unwrap();
    let expected_a = SensorSetView {
        run_id,
        calibrated_at: ended_at.clone(),
        channel_set_id: a.as_ref().and_then(|a| a.channel_set_id),
        channel_run_id: Some(run_id),
        stale: false,
        estimate: accel,
    };
    let expected_g = SensorSetView {
        run_id,
        calibrated_at: ended_at.clone(),
        channel_set_id: a.as_ref().and_then(|a| a.channel_set_id),
        channel_run_id: Some(run_id),
        stale: false,
        estimate: gyro,
    };
    assert_eq!(
        a.as_ref(),
        Some(&expected_a),
        "accelerometer set round-trips"
    );
    assert_eq!(g.as_ref(), Some(&expected_g), "gyro set round-trips");
    assert_eq!(
        store.run_sensor_sets(run_id).await.unwrap(),
        (a.clone(), g.clone())
    );
    assert_eq!(detail.accelerometer, a);
    assert_eq!(detail.gyro, g);

    let view = store
        .current_coefficients(&serial(SERIAL))
        .await
        .unwrap()
        .unwrap();
    assert_eq!((view.run_id, view.channels.len()), (run_id, 2));
    assert_eq!(view.accelerometer, a);
    assert_eq!(view.gyro, g);
    let devices = store.devices().await.unwrap();
    assert_eq!(devices[0].current_run_id, Some(run_id));

    // The parameter list is queryable by SQL, in covariance order.
    let raw = raw_pool(&path).await;
    let rows: Vec<(String, i64, String, f64, f64)> = sqlx::query_as(
        "SELECT s.kind, p.idx, p.name, p.value, p.u
         FROM sensor_parameters p JOIN sensor_sets s ON s.id = p.set_id
         WHERE s.run_id = ? ORDER BY s.kind, p.idx",
    )
    .bind(run_id)
    .fetch_all(&raw)
    .await
    .unwrap();
    assert_eq!(rows.len(), 12 + 21);
    let accel_params = &expected_a.estimate.parameters;
    let b_x = &rows[9];
    assert_eq!(
        (b_x.0.as_str(), b_x.1, b_x.2.as_str()),
        ("accelerometer", 9, "b_x")
    );
    assert_eq!((b_x.3, b_x.4), (accel_params[9].value, accel_params[9].u));
    assert_eq!(rows[12].0, "gyro");
}

#[tokio::test]
async fn history_keeps_older_sets_and_a_failed_run_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("station.db")).await.unwrap();
    let first = full_run(&store, 1e-4, 0.0).await;
    let second = full_run(&store, 2e-4, 0.003).await;
    let failed = store.begin_run(&new_run(SERIAL, "ada")).await.unwrap();
    let outcome = RunOutcome::Failed {
        reason: "gyro bias out of limits".into(),
    };
    assert_eq!(store.finish_run(failed, outcome).await.unwrap(), None);

    let (accel_2, gyro_2) = estimates(0.003);
    let (a, g) = store.current_sensor_sets(&serial(SERIAL)).await.unwrap();
    let (a, g) = (a.unwrap(), g.unwrap());
    assert_eq!((a.run_id, g.run_id), (second, second));
    assert_eq!((a.estimate, g.estimate), (accel_2, gyro_2));

    let (accel_1, gyro_1) = estimates(0.0);
    let (old_a, old_g) = store.run_sensor_sets(first).await.unwrap();
    assert_eq!(
        old_a.unwrap().estimate,
        accel_1,
        "history keeps the first set"
    );
    assert_eq!(old_g.unwrap().estimate, gyro_1);
    assert_eq!(store.run_sensor_sets(failed).await.unwrap(), (None, None));

    let history = store.history(&serial(SERIAL)).await.unwrap();
    let kinds: Vec<(i64, usize, bool)> = history
        .iter()
        .map(|r| (r.id, r.sensor_sets.len(), r.is_current))
        .collect();
    assert_eq!(
        kinds,
        [(failed, 0, false), (second, 2, true), (first, 2, false)]
    );
    let view = store
        .current_coefficients(&serial(SERIAL))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(view.run_id, second);
    assert_eq!(view.channels[0].offset_v, 2e-4);
}

#[tokio::test]
async fn sensor_only_run_serves_coefficients_without_channels() {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device(SERIAL)).await.unwrap();
    let run_id = store.begin_run(&new_run(SERIAL, "ada")).await.unwrap();
    let outcome = RunOutcome::PassedSensors {
        channel: None,
        sensors: sensors(0.0)[..1].to_vec(),
    };
    assert_eq!(store.finish_run(run_id, outcome).await.unwrap(), None);

    let view = store
        .current_coefficients(&serial(SERIAL))
        .await
        .unwrap()
        .expect("a current accelerometer set is current coefficients");
    assert!(view.channels.is_empty());
    assert_eq!(view.run_id, run_id);
    assert_eq!(view.accelerometer.as_ref().unwrap().run_id, run_id);
    assert_eq!(view.gyro, None);
    assert_eq!(
        Some(view.calibrated_at),
        view.accelerometer.map(|a| a.calibrated_at)
    );
    let devices = store.devices().await.unwrap();
    assert_eq!(devices[0].current_run_id, Some(run_id));
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.coefficient_set_id, None);
    assert_eq!(detail.run.sensor_sets, ["accelerometer"]);
    assert_eq!(detail.coefficients, None);
}

#[tokio::test]
async fn triggers_refuse_rewriting_sensor_history() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("station.db");
    let store = Store::open(&path).await.unwrap();
    let run_id = full_run(&store, 1e-4, 0.0).await;
    let raw = raw_pool(&path).await;

    let refused = [
        "UPDATE sensor_sets SET estimate = '{}'".to_owned(),
        "DELETE FROM sensor_sets".to_owned(),
        "UPDATE sensor_parameters SET value = 0".to_owned(),
        "DELETE FROM sensor_parameters".to_owned(),
        // The pointer must stay on a set of its own kind.
        "UPDATE current_sensor_sets SET set_id =
             (SELECT id FROM sensor_sets WHERE kind = 'gyro') WHERE kind = 'accelerometer'"
            .to_owned(),
        // Sets come only from a running run.
        format!(
            "INSERT INTO sensor_sets (run_id, serial, kind, created_at, estimate)
             VALUES ({run_id}, '{SERIAL}', 'accelerometer', 'now', '{{}}')"
        ),
    ];
    for sql in &refused {
        let error = sqlx::query(sqlx::AssertSqlSafe(sql.as_str()))
            .execute(&raw)
            .await
            .err();
        let message = error.map(|e| e.to_string()).unwrap_or_default();
        assert!(
            message.contains("refused")
                || message.contains("running run")
                || message.contains("same serial and kind"),
            "{sql}: expected a trigger to refuse it, got {message:?}"
        );
    }
    let (a, g) = store.current_sensor_sets(&serial(SERIAL)).await.unwrap();
    let (accel, gyro) = estimates(0.0);
    assert_eq!(a.unwrap().estimate, accel);
    assert_eq!(g.unwrap().estimate, gyro);
    assert_eq!(count(&raw, "sensor_parameters").await, 33);
}

#[tokio::test]
async fn bad_estimates_are_refused_naming_the_field_and_nothing_is_stored() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("station.db");
    let store = Store::open(&path).await.unwrap();
    store.upsert_device(&device(SERIAL)).await.unwrap();
    let run_id = store.begin_run(&new_run(SERIAL, "ada")).await.unwrap();
    let (accel, gyro) = estimates(0.0);

    let mut nan_bias = accel.clone();
    nan_bias.bias_mps2[1] = f64::NAN;
    let mut short_covariance = gyro.clone();
    short_covariance.covariance.pop();
    let mut ragged_covariance = accel.clone();
    ragged_covariance.covariance[3].push(0.0);
    let cases = [
        (
            vec![
                NewSensorSet::Accelerometer(nan_bias),
                NewSensorSet::Gyro(gyro.clone()),
            ],
            "accelerometer",
            "bias_mps2[1]",
        ),
        (
            vec![
                NewSensorSet::Accelerometer(accel.clone()),
                NewSensorSet::Gyro(short_covariance),
            ],
            "gyro",
            "covariance has 20 rows",
        ),
        (
            vec![NewSensorSet::Accelerometer(ragged_covariance)],
            "accelerometer",
            "covariance row 3",
        ),
        (
            vec![
                NewSensorSet::Gyro(gyro.clone()),
                NewSensorSet::Gyro(gyro.clone()),
            ],
            "gyro",
            "twice",
        ),
    ];
    for (sets, kind, field) in cases {
        let outcome = RunOutcome::PassedSensors {
            channel: Some(coefficient_set(1e-4, 1.0)),
            sensors: sets,
        };
        let error = store.finish_run(run_id, outcome).await.unwrap_err();
        assert!(
            matches!(error, StorageError::InvalidRecord { .. }),
            "{error:?}"
        );
        let message = error.to_string();
        for part in [format!("run {run_id}"), kind.to_owned(), field.to_owned()] {
            assert!(message.contains(&part), "{message:?} lacks {part:?}");
        }
    }
    let raw = raw_pool(&path).await;
    for table in [
        "coefficient_sets",
        "sensor_sets",
        "sensor_parameters",
        "current_sensor_sets",
    ] {
        assert_eq!(count(&raw, table).await, 0, "{table} is empty");
    }
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(
        detail.run.status,
        RunStatus::Running,
        "the run is not ended"
    );
    assert_eq!(
        store.current_coefficients(&serial(SERIAL)).await.unwrap(),
        None
    );

    // The run can still pass with good estimates.
    let outcome = RunOutcome::PassedSensors {
        channel: None,
        sensors: vec![NewSensorSet::Gyro(gyro)],
    };
    store.finish_run(run_id, outcome).await.unwrap();
    assert_eq!(count(&raw, "sensor_sets").await, 1);
}

#[tokio::test]
async fn coefficients_json_and_device_page_carry_the_sensor_sets() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(&dir.path().join("station.db")).await.unwrap();
    store.upsert_device(&device(SERIAL)).await.unwrap();
    let mut run = new_run(SERIAL, "<script>alert(1)</script>");
    run.procedure = "full".into();
    let run_id = store.begin_run(&run).await.unwrap();
    let outcome = RunOutcome::PassedSensors {
        channel: Some(coefficient_set(1.25e-4, 1.0000123)),
        sensors: sensors(0.0),
    };
    store.finish_run(run_id, outcome).await.unwrap();
    let server = Server::start(store).await;
    let (accel, gyro) = estimates(0.0);

    let (status, json) = server
        .get_json(&format!("/api/devices/{SERIAL}/coefficients"))
        .await;
    assert_eq!(status, 200);
    let a = &json["accelerometer"];
    assert_eq!(a["run_id"], run_id);
    assert_eq!(a["version"], 1);
    assert_eq!(a["model"], "linear");
    assert_eq!(a["bias_mps2"][0].as_f64(), Some(accel.bias_mps2[0]));
    assert_eq!(
        a["scale_misalignment"][1][1].as_f64(),
        Some(accel.scale_misalignment[1][1])
    );
    assert_eq!(a["covariance"].as_array().unwrap().len(), 12);
    assert_eq!(a["parameters"][9]["name"], "b_x");
    assert_eq!(a["residuals"].as_array().unwrap().len(), 7);
    let g = &json["gyro"];
    assert_eq!(g["g_sensitivity_model"], "full");
    assert_eq!(g["bias_rad_s"][2].as_f64(), Some(gyro.bias_rad_s[2]));
    assert!(g["g_sensitivity_rad_s_per_mps2"].is_array());
    assert_eq!(json["channels"].as_array().unwrap().len(), 2);
    let (_, detail) = server.get_json(&format!("/api/runs/{run_id}")).await;
    assert_eq!(detail["accelerometer"], *a);
    assert_eq!(
        detail["run"]["sensor_sets"],
        serde_json::json!(["accelerometer", "gyro"])
    );

    let (status, page) = server.get(&format!("/devices/{SERIAL}")).await;
    assert_eq!(status, 200);
    // The template engine escapes "/" too; compare the text a browser shows.
    assert!(!page.contains("<script>"));
    let page = html_escape::decode_html_entities(&page).into_owned();
    // Bias x in mg, its uncertainty, the scale error in ppm and a misalignment in mrad.
    let mg = |x: f64| x / 9.80665 * 1e3;
    let expected = [
        "bias (mg)".to_owned(),
        format!("{:+.4}", mg(accel.bias_mps2[0])),
        format!("{:.4}", mg(accel.bias_u_mps2[0])),
        format!("{:+.4}", (accel.scale_misalignment[0][0] - 1.0) * 1e6),
        format!("{:+.4}", accel.scale_misalignment[0][1] * 1e3),
        "bias (°/h)".to_owned(),
        format!(
            "{:+.4}",
            gyro.bias_rad_s[0] * 180.0 / std::f64::consts::PI * 3600.0
        ),
        format!("{:+.4}", (gyro.scale_misalignment[1][1] - 1.0) * 1e2),
        "(°/h)/g".to_owned(),
        "Verification residuals".to_owned(),
    ];
    for value in &expected {
        assert!(page.contains(value.as_str()), "device page lacks {value:?}");
    }
    assert!(page.contains("<script>alert(1)</script>"));
    assert!(page.contains(&format!(
        "Current accelerometer set — run <a href=\"/runs/{run_id}\">"
    )));
}
