//! Storage tests on real SQLite files in a temporary directory.

use std::path::Path;

use strapcal::storage::{RunEvent, RunOutcome, RunStatus, StorageError, Store};

use crate::fixtures::{coefficient_set, device, measurement, new_run, serial};

async fn store_in(dir: &tempfile::TempDir) -> Store {
    Store::open(&dir.path().join("station.db"))
        .await
        .expect("open store")
}

/// A second, raw connection to the store's file, for writes the API does not offer.
async fn raw_pool(path: &Path) -> sqlx::SqlitePool {
    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(path)
        .foreign_keys(true);
    sqlx::SqlitePool::connect_with(options)
        .await
        .expect("raw pool")
}

async fn passed_run(store: &Store, serial_text: &str, offset_v: f64) -> (i64, i64) {
    store.upsert_device(&device(serial_text)).await.unwrap();
    let run_id = store.begin_run(&new_run(serial_text, "ada")).await.unwrap();
    store
        .add_measurements(run_id, &[measurement("offset", "pass")])
        .await
        .unwrap();
    let set_id = store
        .finish_run(
            run_id,
            RunOutcome::Passed(coefficient_set(offset_v, 1.00001)),
        )
        .await
        .unwrap()
        .expect("a passed run returns its set id");
    (run_id, set_id)
}

#[tokio::test]
async fn passed_run_becomes_the_current_coefficients() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let (run_id, _) = passed_run(&store, "SB-001", 1.25e-4).await;

    let view = store
        .current_coefficients(&serial("SB-001"))
        .await
        .unwrap()
        .expect("current set");
    assert_eq!(view.serial, serial("SB-001"));
    assert_eq!(view.run_id, run_id);
    assert_eq!(view.channels.len(), 2);
    assert_eq!(view.channels[1].index, 1);
    assert_eq!(view.channels[1].name, "ay");
    assert_eq!(view.channels[1].offset_v, 2.5e-4);
    assert_eq!(view.channels[0].gain, 1.00001);
    assert_eq!(view.channels[0].gain_u, 3e-6);
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.status, RunStatus::Passed);
    assert_eq!(Some(view.calibrated_at.clone()), detail.run.ended_at);
    assert!(chrono::DateTime::parse_from_rfc3339(&view.calibrated_at).is_ok());
}

#[tokio::test]
async fn failed_or_aborted_run_leaves_the_current_set_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let (first_run, _) = passed_run(&store, "SB-001", 1e-4).await;

    let failed = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    store
        .add_measurements(failed, &[measurement("offset", "fail")])
        .await
        .unwrap();
    let outcome = RunOutcome::Failed {
        reason: "offset out of limits".into(),
    };
    assert_eq!(store.finish_run(failed, outcome).await.unwrap(), None);
    let aborted = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    let outcome = RunOutcome::Aborted {
        reason: "operator stop".into(),
    };
    assert_eq!(store.finish_run(aborted, outcome).await.unwrap(), None);

    let view = store.current_coefficients(&serial("SB-001")).await.unwrap();
    assert_eq!(view.unwrap().run_id, first_run);
    let history = store.history(&serial("SB-001")).await.unwrap();
    let ids: Vec<i64> = history.iter().map(|r| r.id).collect();
    assert_eq!(ids, vec![aborted, failed, first_run], "newest first");
    assert_eq!(history[0].status, RunStatus::Aborted);
    assert_eq!(history[0].reason.as_deref(), Some("operator stop"));
    assert_eq!(history[1].status, RunStatus::Failed);
    assert_eq!(history[1].failed_measurements, 1);
    assert_eq!(history[1].coefficient_set_id, None);
    assert!(history[2].is_current);
}

#[tokio::test]
async fn history_keeps_every_coefficient_set() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let (first_run, first_set) = passed_run(&store, "SB-001", 1e-4).await;
    let (second_run, second_set) = passed_run(&store, "SB-001", 3e-4).await;
    assert_ne!(first_set, second_set);

    let current = store.current_coefficients(&serial("SB-001")).await.unwrap();
    assert_eq!(current.unwrap().run_id, second_run);
    let old = store.run_detail(first_run).await.unwrap().unwrap();
    assert_eq!(old.run.coefficient_set_id, Some(first_set));
    assert!(!old.run.is_current);
    assert_eq!(old.coefficients.unwrap().channels[0].offset_v, 1e-4);
    let history = store.history(&serial("SB-001")).await.unwrap();
    assert_eq!(history.len(), 2);
    assert!(history[0].is_current && !history[1].is_current);
}

#[tokio::test]
async fn triggers_refuse_rewriting_history() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("station.db");
    let store = Store::open(&path).await.unwrap();
    let (run_id, set_id) = passed_run(&store, "SB-001", 1e-4).await;
    let raw = raw_pool(&path).await;

    let refused = [
        "UPDATE coefficients SET value = 0",
        "DELETE FROM coefficients",
        "UPDATE coefficient_sets SET kind = 'gyro'",
        "DELETE FROM coefficient_sets",
        "UPDATE measurements SET value = 0",
        "DELETE FROM measurements",
        "UPDATE runs SET status = 'failed', reason = 'rewritten'",
        "DELETE FROM runs",
    ];
    for sql in refused {
        let error = sqlx::query(sql).execute(&raw).await.err();
        let message = error.map(|e| e.to_string()).unwrap_or_default();
        assert!(
            message.contains("refused") || message.contains("never") || message.contains("only"),
            "{sql}: expected a trigger to refuse it, got {message:?}"
        );
    }
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.run.status, RunStatus::Passed);
    assert_eq!(detail.run.coefficient_set_id, Some(set_id));
    assert_eq!(detail.measurements.len(), 1);
}

#[tokio::test]
async fn finishing_a_run_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let (run_id, _) = passed_run(&store, "SB-001", 1e-4).await;

    let again = RunOutcome::Failed {
        reason: "late".into(),
    };
    let error = store.finish_run(run_id, again).await.unwrap_err();
    assert!(
        matches!(
            error,
            StorageError::RunNotRunning {
                status: RunStatus::Passed,
                ..
            }
        ),
        "{error:?}"
    );
    assert!(error.to_string().contains(&format!("run {run_id}")));
    let error = store
        .add_measurements(run_id, &[measurement("late", "pass")])
        .await
        .unwrap_err();
    assert!(
        matches!(error, StorageError::RunNotRunning { .. }),
        "{error:?}"
    );
    let missing = store
        .finish_run(9999, RunOutcome::Aborted { reason: "x".into() })
        .await
        .unwrap_err();
    assert!(matches!(missing, StorageError::UnknownRun { run_id: 9999 }));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_runs_on_one_file_are_all_stored() {
    const BOARDS: usize = 6;
    const SERIALS: usize = 4; // boards 4 and 5 calibrate the same serials as boards 0 and 1
    const BATCHES: usize = 10;
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;

    let mut tasks = tokio::task::JoinSet::new();
    for board in 0..BOARDS {
        let store = store.clone();
        tasks.spawn(async move {
            let serial_text = format!("SB-{:03}", board % SERIALS);
            store.upsert_device(&device(&serial_text)).await?;
            let run_id = store.begin_run(&new_run(&serial_text, "ada")).await?;
            for batch in 0..BATCHES {
                let items = vec![measurement(&format!("m{batch}"), "pass"); 5];
                store.add_measurements(run_id, &items).await?;
                let event = RunEvent::new("offset", None, "plan", format!("batch {batch}"));
                store.add_event(run_id, &event).await?;
            }
            let outcome = RunOutcome::Passed(coefficient_set(board as f64 * 1e-5, 1.0));
            store.finish_run(run_id, outcome).await?;
            Ok::<_, StorageError>(run_id)
        });
    }
    let mut run_ids = Vec::new();
    while let Some(joined) = tasks.join_next().await {
        run_ids.push(joined.expect("task panicked").expect("storage failed"));
    }
    assert_eq!(run_ids.len(), BOARDS);

    let devices = store.devices().await.unwrap();
    assert_eq!(devices.len(), SERIALS);
    for run_id in &run_ids {
        let detail = store.run_detail(*run_id).await.unwrap().unwrap();
        assert_eq!(detail.measurements.len(), 5 * BATCHES);
        assert_eq!(detail.events.len(), BATCHES);
        assert!(detail.coefficients.is_some());
    }
    for device in devices {
        let history = store.history(&device.serial).await.unwrap();
        let current = store.current_coefficients(&device.serial).await.unwrap();
        let current_run = current.expect("every serial has a current set").run_id;
        let current_flags: Vec<i64> = history
            .iter()
            .filter(|r| r.is_current)
            .map(|r| r.id)
            .collect();
        assert_eq!(
            current_flags,
            vec![current_run],
            "exactly one current run per serial"
        );
        assert_eq!(device.current_run_id, Some(current_run));
    }
}

#[tokio::test]
async fn unknown_serial_has_no_coefficients_and_no_history() {
    let dir = tempfile::tempdir().unwrap();
    let store = store_in(&dir).await;
    let nobody = serial("NOBODY");
    assert_eq!(store.current_coefficients(&nobody).await.unwrap(), None);
    assert!(store.history(&nobody).await.unwrap().is_empty());
    assert!(!store.device_exists(&nobody).await.unwrap());
    assert_eq!(store.run_detail(42).await.unwrap(), None);
}

#[tokio::test]
async fn begin_run_for_an_unknown_device_is_refused() {
    let store = Store::open_in_memory().await.unwrap();
    let error = store
        .begin_run(&new_run("SB-404", "ada"))
        .await
        .unwrap_err();
    assert!(
        matches!(error, StorageError::UnknownDevice { .. }),
        "{error:?}"
    );
    assert!(error.to_string().contains("SB-404"));
}

#[tokio::test]
async fn device_summary_reports_latest_run_and_current_set() {
    let store = Store::open_in_memory().await.unwrap();
    let (passed, _) = passed_run(&store, "SB-001", 1e-4).await;
    let running = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    store.upsert_device(&device("SB-002")).await.unwrap();

    let devices = store.devices().await.unwrap();
    assert_eq!(devices.len(), 2);
    let first = &devices[0];
    assert_eq!(first.serial, serial("SB-001"));
    assert_eq!(first.runs, 2);
    assert_eq!(first.last_status, Some(RunStatus::Running));
    assert_eq!(first.current_run_id, Some(passed));
    let detail = store.run_detail(running).await.unwrap().unwrap();
    assert_eq!(
        first.last_run_at.as_deref(),
        Some(detail.run.started_at.as_str())
    );
    assert_eq!(devices[1].runs, 0);
    assert_eq!(devices[1].last_status, None);
    assert!(store.device_exists(&serial("SB-002")).await.unwrap());
}

#[tokio::test]
async fn run_detail_holds_configuration_measurements_and_events() {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device("SB-001")).await.unwrap();
    let run_id = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    let items = [measurement("a", "pass"), measurement("b", "marginal")];
    store.add_measurements(run_id, &items).await.unwrap();
    let event = RunEvent::new(
        "gain",
        Some("ay".into()),
        "stage_rejected",
        "noise too high",
    );
    store.add_event(run_id, &event).await.unwrap();

    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.config_toml, new_run("SB-001", "ada").config_toml);
    assert_eq!(detail.measurements, items.to_vec());
    assert_eq!(detail.events.len(), 1);
    assert_eq!(detail.events[0].event, event);
    assert_eq!(detail.run.status, RunStatus::Running);
    assert_eq!(detail.run.ended_at, None);
    assert_eq!(detail.coefficients, None);
}

#[tokio::test]
async fn non_finite_numbers_are_refused_before_writing() {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device("SB-001")).await.unwrap();
    let run_id = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    let mut bad = measurement("nan", "pass");
    bad.value = f64::NAN;
    let error = store
        .add_measurements(run_id, &[measurement("ok", "pass"), bad])
        .await;
    assert!(matches!(error, Err(StorageError::InvalidRecord { .. })));
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert!(detail.measurements.is_empty(), "all or none");
}

#[tokio::test]
async fn reopening_a_file_keeps_its_history() {
    let dir = tempfile::tempdir().unwrap();
    let (run_id, _) = {
        let store = store_in(&dir).await;
        let ids = passed_run(&store, "SB-001", 1e-4).await;
        store.close().await;
        ids
    };
    let store = store_in(&dir).await;
    let view = store.current_coefficients(&serial("SB-001")).await.unwrap();
    assert_eq!(view.unwrap().run_id, run_id);
}

#[tokio::test]
async fn open_error_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing-dir").join("station.db");
    let error = Store::open(&path).await.unwrap_err();
    assert!(error.to_string().contains("missing-dir"), "{error}");
}
