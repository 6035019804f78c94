//! The NVM state below and above the station: the schema and `Store::record_nvm` refuse what
//! does not fit (a finished run, a cleared state, contents that do not fit the state), and
//! the HTTP API and the device page, on a real server on loopback, say when the block's NVM
//! does not hold the current set.

use strapcal::storage::{NvmState, RunStatus, StorageError};
use strapcal_drivers::ChannelCoefficients;
use strapcal_drivers::mock::{SimBoard, SimDevice};

use crate::http::Server;
use crate::nvm::channels;
use crate::support::{block, file_store, quick_config};

#[tokio::test]
async fn the_nvm_state_is_recorded_only_while_running_and_never_cleared() {
    use crate::fixtures::{coefficient_set, device, new_run};
    use strapcal::storage::RunOutcome;
    let (dir, store) = file_store().await;
    store.upsert_device(&device("SB-NVM")).await.unwrap();
    let run = store.begin_run(&new_run("SB-NVM", "ada")).await.unwrap();
    let table = [ChannelCoefficients {
        offset_v: 1e-4,
        gain: 1.0001,
    }];
    let refused = store
        .record_nvm(run, NvmState::Unverified, Some(&table))
        .await;
    assert!(
        matches!(refused, Err(StorageError::InvalidRecord { .. })),
        "{refused:?}"
    );
    let refused = store.record_nvm(run, NvmState::New, None).await;
    assert!(
        matches!(refused, Err(StorageError::InvalidRecord { .. })),
        "{refused:?}"
    );
    let nan = [ChannelCoefficients {
        offset_v: f64::NAN,
        gain: 1.0,
    }];
    let refused = store.record_nvm(run, NvmState::New, Some(&nan)).await;
    assert!(
        matches!(&refused, Err(StorageError::InvalidRecord { problem, .. }) if problem.contains("channel 0")),
        "{refused:?}"
    );
    store
        .record_nvm(run, NvmState::Unverified, None)
        .await
        .unwrap();
    store
        .record_nvm(run, NvmState::New, Some(&table))
        .await
        .unwrap();
    store
        .finish_run(run, RunOutcome::Passed(coefficient_set(1e-4, 1.0001)))
        .await
        .unwrap();
    let refused = store.record_nvm(run, NvmState::Unverified, None).await;
    assert!(
        matches!(refused, Err(StorageError::RunNotRunning { .. })),
        "{refused:?}"
    );
    assert!(matches!(
        store.record_nvm(run + 1, NvmState::Unverified, None).await,
        Err(StorageError::UnknownRun { .. })
    ));

    // Below the API: the schema itself refuses changing a finished run's NVM state, clearing
    // it while running, contents that do not fit the state, and unknown states.
    let url = format!("sqlite://{}", dir.path().join("strapcal.db").display());
    let pool = sqlx::SqlitePool::connect(&url).await.unwrap();
    let update = |sql: &'static str| {
        let pool = pool.clone();
        async move { sqlx::query(sql).bind(run).execute(&pool).await }
    };
    let err = update("UPDATE runs SET nvm_state = 'unverified', nvm_contents = NULL WHERE id = ?")
        .await
        .unwrap_err();
    assert!(
        err.to_string().contains("finished") || err.to_string().contains("only while running"),
        "{err}"
    );
    let running = store.begin_run(&new_run("SB-NVM", "ada")).await.unwrap();
    store
        .record_nvm(running, NvmState::Unverified, None)
        .await
        .unwrap();
    for sql in [
        "UPDATE runs SET nvm_state = NULL WHERE id = ?",
        "UPDATE runs SET nvm_state = 'garbled' WHERE id = ?",
        "UPDATE runs SET nvm_state = 'restored' WHERE id = ?",
        "UPDATE runs SET nvm_contents = '[]' WHERE id = ?",
    ] {
        let result = sqlx::query(sql).bind(running).execute(&pool).await;
        assert!(result.is_err(), "{sql} was accepted");
    }
    let history = store
        .history(&crate::fixtures::serial("SB-NVM"))
        .await
        .unwrap();
    assert_eq!(history[0].nvm_state, Some(NvmState::Unverified));
    assert_eq!(history[1].nvm_state, Some(NvmState::New));
    pool.close().await;
}

#[tokio::test]
async fn the_api_and_the_device_page_say_when_the_nvm_does_not_hold_the_current_set() {
    let config = quick_config();
    let (_dir, store) = file_store().await;
    // T-90: a passed run, then a run whose write and restore do not verify.
    let mut bad = block(90);
    bad.faults.nvm_offset_corruption_v = Some(1e-6);
    bad.faults.nvm_corrupt_writes = vec![2, 3];
    let mut board = SimBoard::new(SimDevice::new(bad.clone()));
    assert_eq!(
        channels(&mut board, &config, &store).await.status,
        RunStatus::Passed
    );
    let failed = channels(&mut board, &config, &store).await;
    assert_eq!(failed.log.nvm_state, Some(NvmState::Unverified));
    // T-91: one clean run.
    let good = block(91);
    let passed = channels(
        &mut SimBoard::new(SimDevice::new(good.clone())),
        &config,
        &store,
    )
    .await;
    let server = Server::start(store.clone()).await;

    let (status, json) = server.get_json("/api/devices/T-90/coefficients").await;
    assert_eq!(status, 200);
    assert_eq!(json["nvm"]["state"], "unverified");
    assert_eq!(json["nvm"]["run_id"], failed.run_id.unwrap());
    assert_eq!(json["nvm"]["holds_current_set"], false);
    assert!(
        json["nvm"]["message"]
            .as_str()
            .unwrap()
            .contains("no stored set")
    );
    let (_, json) = server.get_json("/api/devices/T-91/coefficients").await;
    assert_eq!(json["nvm"]["state"], "new");
    assert_eq!(json["nvm"]["holds_current_set"], true);

    let (status, devices) = server.get_json("/api/devices").await;
    assert_eq!(status, 200);
    let devices = devices["devices"].as_array().unwrap();
    assert_eq!(devices[0]["serial"], "T-90");
    assert_eq!(devices[0]["nvm"]["state"], "unverified");
    assert_eq!(devices[1]["nvm"]["state"], "new");
    let (_, runs) = server.get_json("/api/devices/T-90/runs").await;
    assert_eq!(runs[0]["nvm_state"], "unverified");
    assert_eq!(runs[1]["nvm_state"], "new");
    let (_, run) = server
        .get_json(&format!("/api/runs/{}", passed.run_id.unwrap()))
        .await;
    assert_eq!(run["run"]["nvm_state"], "new");

    let (status, page) = server.get("/devices/T-90").await;
    assert_eq!(status, 200);
    assert!(
        page.contains("nvm-warning") && page.contains("does not hold the current channel set"),
        "{page}"
    );
    let (_, page) = server.get("/devices/T-91").await;
    assert!(
        !page.contains("nvm-warning") && page.contains("NVM: new"),
        "{page}"
    );
    // The device list marks the one whose NVM does not hold its current set.
    let (_, list) = server.get("/devices").await;
    assert_eq!(list.matches("class=\"nvm-warning\"").count(), 1, "{list}");
}
