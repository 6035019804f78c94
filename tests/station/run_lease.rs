//! Run leases in the store: expired runs become `interrupted` with their partial data, live
//! ones are left alone, old databases migrate, events keep their own time.

use std::time::Duration;

use strapcal::storage::{RunEvent, RunLease, RunOutcome, RunStatus, StorageError, Store};

use crate::fixtures::{coefficient_set, device, measurement, new_run, serial};

/// A lease of another station process (pid 4242 on host `bench-b`).
fn lease(expiry: Duration) -> RunLease {
    RunLease {
        host: "bench-b".into(),
        pid: 4242,
        expiry,
    }
}

#[tokio::test]
async fn an_expired_run_is_interrupted_with_its_partial_data_and_never_current() {
    let (_dir, store) = crate::support::file_store().await;
    store.upsert_device(&device("SB-L1")).await.unwrap();
    let passed = store.begin_run(&new_run("SB-L1", "ada")).await.unwrap();
    let set = coefficient_set(1e-4, 1.0);
    store
        .finish_run(passed, RunOutcome::Passed(set))
        .await
        .unwrap();

    let dead = store
        .begin_run_with_lease(&new_run("SB-L1", "ada"), &lease(Duration::ZERO))
        .await
        .unwrap();
    let items = [measurement("a", "pass"), measurement("b", "fail")];
    store.add_measurements(dead, &items).await.unwrap();
    let event = RunEvent::new("pilot", None, "plan", "N = 12");
    store.add_event(dead, &event).await.unwrap();
    tokio::time::sleep(Duration::from_millis(5)).await; // past the zero-length lease

    let interrupted = store.interrupt_expired_runs().await.unwrap();
    assert_eq!(interrupted.len(), 1, "{interrupted:?}");
    assert_eq!(interrupted[0].run_id, dead);
    let detail = store.run_detail(dead).await.unwrap().unwrap();
    assert_eq!(detail.run.status, RunStatus::Interrupted);
    let reason = detail.run.reason.clone().unwrap();
    assert!(
        reason.starts_with("station stopped without finishing the run (lease of pid 4242 on host bench-b expired at "),
        "{reason}"
    );
    assert!(detail.run.ended_at.is_some());
    assert_eq!(detail.measurements, items.to_vec());
    assert_eq!(detail.events.len(), 1);
    assert_eq!(detail.events[0].event, event);
    assert!(!detail.run.is_current);

    let current = store.current_coefficients(&serial("SB-L1")).await.unwrap();
    assert_eq!(current.unwrap().run_id, passed);
    let devices = store.devices().await.unwrap();
    assert_eq!(devices[0].last_status, Some(RunStatus::Interrupted));
    assert_eq!(devices[0].current_run_id, Some(passed));

    // It never becomes current, and its dead holder can no longer renew or finish it.
    let late = store
        .finish_run(dead, RunOutcome::Passed(coefficient_set(2e-4, 1.0)))
        .await
        .unwrap_err();
    assert!(
        matches!(
            late,
            StorageError::RunNotRunning {
                status: RunStatus::Interrupted,
                ..
            }
        ),
        "{late}"
    );
    let renew = store
        .heartbeat(dead, &lease(Duration::ZERO))
        .await
        .unwrap_err();
    assert!(
        matches!(renew, StorageError::RunNotRunning { .. }),
        "{renew}"
    );
    assert!(store.interrupt_expired_runs().await.unwrap().is_empty());
}

#[tokio::test]
async fn a_run_with_a_live_lease_is_left_alone_and_its_heartbeat_keeps_it() {
    let (_dir, store) = crate::support::file_store().await;
    store.upsert_device(&device("SB-L2")).await.unwrap();
    let held = lease(Duration::from_secs(3600));
    let live = store
        .begin_run_with_lease(&new_run("SB-L2", "ada"), &held)
        .await
        .unwrap();
    store.heartbeat(live, &held).await.unwrap();
    assert!(store.interrupt_expired_runs().await.unwrap().is_empty());
    let run = store.run_detail(live).await.unwrap().unwrap().run;
    assert_eq!(run.status, RunStatus::Running);
    store
        .finish_run(live, RunOutcome::Passed(coefficient_set(1e-4, 1.0)))
        .await
        .unwrap();
}

/// The host name the store compares leases with (Linux: the kernel's).
fn this_host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .unwrap()
        .trim()
        .to_owned()
}

#[tokio::test]
async fn a_run_whose_process_on_this_host_is_gone_is_interrupted_before_its_lease_expires() {
    let (_dir, store) = crate::support::file_store().await;
    store.upsert_device(&device("SB-L4")).await.unwrap();
    // A process that existed and is gone: a child that has exited and been reaped.
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let gone_pid = child.id();
    child.wait().unwrap();
    let hour = Duration::from_secs(3600);
    let gone = RunLease {
        host: this_host(),
        pid: gone_pid,
        expiry: hour,
    };
    let dead = store
        .begin_run_with_lease(&new_run("SB-L4", "ada"), &gone)
        .await
        .unwrap();
    // Held by a live process of this host (pid 1), and by a pid on another host: both live
    // leases, left alone.
    let init = RunLease {
        host: this_host(),
        pid: 1,
        expiry: hour,
    };
    let alive = store
        .begin_run_with_lease(&new_run("SB-L4", "ada"), &init)
        .await
        .unwrap();
    let remote = store
        .begin_run_with_lease(&new_run("SB-L4", "ada"), &lease(hour))
        .await
        .unwrap();

    let interrupted = store.interrupt_expired_runs().await.unwrap();
    assert_eq!(
        interrupted.iter().map(|r| r.run_id).collect::<Vec<_>>(),
        [dead],
        "{interrupted:?}"
    );
    let reason = &interrupted[0].reason;
    assert!(
        reason.contains(&format!("pid {gone_pid} on host")) && reason.ends_with("is gone)"),
        "{reason}"
    );
    for live in [alive, remote] {
        let run = store.run_detail(live).await.unwrap().unwrap().run;
        assert_eq!(run.status, RunStatus::Running, "run {live}");
    }
}

#[tokio::test]
async fn an_event_keeps_the_time_it_happened() {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device("SB-L3")).await.unwrap();
    let run_id = store.begin_run(&new_run("SB-L3", "ada")).await.unwrap();
    let mut event = RunEvent::new("pilot", None, "plan", "N = 12");
    event.at = "2026-12-16T01:02:03.456789Z".into();
    store.add_event(run_id, &event).await.unwrap();
    let mut offset = RunEvent::new("pilot", None, "plan", "in another zone");
    offset.at = "2026-12-16T03:02:03.5+02:00".into();
    store.add_event(run_id, &offset).await.unwrap();
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(detail.events[0].event.at, "2026-12-16T01:02:03.456789Z");
    assert_eq!(detail.events[1].event.at, "2026-12-16T01:02:03.500000Z");

    let mut bad = RunEvent::new("pilot", None, "plan", "no time");
    bad.at = "yesterday".into();
    let err = store.add_event(run_id, &bad).await.unwrap_err();
    assert!(
        matches!(&err, StorageError::InvalidRecord { what, .. } if what.contains(&format!("run {run_id}"))),
        "{err}"
    );
    assert!(err.to_string().contains("yesterday"), "{err}");
}

/// The migrations before the run lifecycle, as files (their checksums are those of the
/// repository's, so the store sees them applied).
fn old_migrations(dir: &std::path::Path) {
    let all = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations");
    for entry in std::fs::read_dir(all).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        if name.as_str() < "20261216000000" {
            std::fs::copy(&path, dir.join(name)).unwrap();
        }
    }
}

#[tokio::test]
async fn a_database_of_the_old_schema_migrates_and_keeps_its_runs() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("old.db");
    let old = dir.path().join("old-migrations");
    std::fs::create_dir(&old).unwrap();
    old_migrations(&old);
    let options = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(&db)
        .create_if_missing(true)
        .foreign_keys(true);
    let pool = sqlx::SqlitePool::connect_with(options).await.unwrap();
    sqlx::migrate::Migrator::new(old.as_path())
        .await
        .unwrap()
        .run(&pool)
        .await
        .unwrap();
    let insert_run = "INSERT INTO runs (serial, procedure, started_at, status, station_id,
                          operator, config_toml, reference_instrument, reference_certificate,
                          reference_value_v, reference_u_v, software_version, board)
                      VALUES ('SB-OLD', 'channels', ?, ?, 's', 'ada', '', 'i', 'c', 10.0, 2e-5,
                              'old', 'serial:/dev/pts/1')";
    sqlx::query(
        "INSERT INTO devices VALUES ('SB-OLD', '2026-12-01T00:00:00.000000Z', '1.0',
                                    '[\"ax\"]', 24, 2.5, '2026-12-01T00:00:00.000000Z')",
    )
    .execute(&pool)
    .await
    .unwrap();
    sqlx::query(insert_run)
        .bind("2026-12-01T00:00:00.000000Z")
        .bind("running")
        .execute(&pool)
        .await
        .unwrap();
    sqlx::query(
        "INSERT INTO measurements (run_id, step, name, value, unit, u) VALUES (1, 's', 'm', 1.0, 'V', 0.1)",
    )
    .execute(&pool)
    .await
    .unwrap();
    sqlx::query(insert_run)
        .bind("2026-12-02T00:00:00.000000Z")
        .bind("running")
        .execute(&pool)
        .await
        .unwrap();
    sqlx::query(
        "UPDATE runs SET status = 'failed', reason = 'limits', ended_at = '2026-12-02T00:10:00.000000Z' WHERE id = 2",
    )
    .execute(&pool)
    .await
    .unwrap();
    pool.close().await;

    let store = Store::open(&db).await.unwrap();
    let history = store.history(&serial("SB-OLD")).await.unwrap();
    assert_eq!(history.len(), 2);
    assert_eq!(history[0].status, RunStatus::Failed);
    assert_eq!(history[0].reason.as_deref(), Some("limits"));
    assert_eq!(history[1].status, RunStatus::Running);
    assert_eq!(history[1].measurements, 1);

    // A run from before leases has none: the next start finds it dead.
    let interrupted = store.interrupt_expired_runs().await.unwrap();
    assert_eq!(interrupted.len(), 1);
    assert_eq!(interrupted[0].run_id, 1);
    let run = store.run_detail(1).await.unwrap().unwrap();
    assert_eq!(run.run.status, RunStatus::Interrupted);
    assert_eq!(
        run.run.ended_at.as_deref(),
        Some("2026-12-01T00:00:00.000000Z")
    );
    assert_eq!(run.measurements.len(), 1);

    // The invariants survive the rebuild: finished runs are frozen, runs are never deleted,
    // measurements only go to running runs.
    let pool = sqlx::SqlitePool::connect_with(
        sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&db)
            .foreign_keys(true),
    )
    .await
    .unwrap();
    for refused in [
        "UPDATE runs SET operator = 'eve' WHERE id = 2",
        "DELETE FROM runs WHERE id = 2",
        "INSERT INTO measurements (run_id, step, name, value, unit, u) VALUES (1, 's', 'late', 1.0, 'V', 0.1)",
        "INSERT INTO runs (serial, procedure, started_at, status, station_id, operator, config_toml,
                           reference_instrument, reference_certificate, reference_value_v,
                           reference_u_v, software_version, board)
         VALUES ('NOBODY', 'channels', 't', 'running', 's', 'a', '', 'i', 'c', 1.0, 1.0, 'v', 'b')",
    ] {
        assert!(sqlx::query(refused).execute(&pool).await.is_err(), "{refused}");
    }
    pool.close().await;
    drop(store);
}
