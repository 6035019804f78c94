//! `strapcal dev populate`: a small database built through the real binary, read back through
//! the CLI, the store and the HTTP API.

use serde_json::Value;
use strapcal::storage::Store;

use crate::cli::strapcal;
use crate::fixtures::serial;
use crate::http::Server;

/// Rows of `table`.
async fn count(store: &Store, table: &str) -> i64 {
    store
        .table_counts()
        .await
        .unwrap()
        .into_iter()
        .find(|(t, _)| *t == table)
        .unwrap_or_else(|| panic!("no count of {table}"))
        .1
}

#[tokio::test]
async fn fifty_devices_two_runs_each_are_served_like_real_ones() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("populated.db");
    let out = strapcal()
        .args(["dev", "populate", "--db"])
        .arg(&db)
        .args([
            "--devices",
            "50",
            "--runs-per-device",
            "2",
            "--full-every",
            "10",
        ])
        .args(["--batch", "16"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "populate failed: {stderr}");
    assert!(stderr.contains("50 / 50 devices"), "{stderr}");

    let store = Store::open(&db).await.unwrap();
    // 50 copies plus the template block SIM-0000000 and its two real runs.
    assert_eq!(count(&store, "devices").await, 51);
    assert_eq!(count(&store, "runs").await, 2 + 50 * 2);
    assert_eq!(count(&store, "coefficient_sets").await, 2 + 50 * 2);
    assert_eq!(count(&store, "current_coefficients").await, 51);
    // SIM-0000010, …, SIM-0000050 end with a copy of the full run; the template has its own.
    assert_eq!(count(&store, "sensor_sets").await, 2 * (1 + 5));
    assert_eq!(count(&store, "current_sensor_sets").await, 2 * (1 + 5));
    let coefficients = count(&store, "coefficients").await;
    assert_eq!(
        coefficients % (2 + 50 * 2),
        0,
        "same set size for every run"
    );

    // Serial order is creation order, and every copied run finished.
    let history = store.history(&serial("SIM-0000042")).await.unwrap();
    assert_eq!(history.len(), 2);
    assert!(history[0].started_at > history[1].started_at);
    assert!(history.iter().all(|r| r.ended_at.is_some()));
    let earlier = store.history(&serial("SIM-0000041")).await.unwrap();
    assert!(earlier[1].started_at < history[1].started_at);

    // Refused a second time without --append; accepted with it, numbering on.
    let again = strapcal()
        .args(["dev", "populate", "--devices", "1", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--append"));
    let zero = strapcal()
        .args(["dev", "populate", "--devices", "0", "--db"])
        .arg(dir.path().join("other.db"))
        .output()
        .unwrap();
    assert!(!zero.status.success());

    let cli = strapcal()
        .args(["coefficients", "SIM-0000042", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        cli.status.success(),
        "{}",
        String::from_utf8_lossy(&cli.stderr)
    );
    let view: Value = serde_json::from_slice(&cli.stdout).unwrap();
    assert_eq!(view["serial"], "SIM-0000042");
    assert_eq!(view["run_id"], history[0].id);
    let channels = view["channels"].as_array().unwrap().len();
    assert!(channels > 0);
    assert_eq!(view["nvm"]["state"], "new", "{}", view["nvm"]);
    assert_eq!(view["nvm"]["holds_current_set"], true, "{}", view["nvm"]);

    let server = Server::start(store.clone()).await;
    let (status, json) = server
        .get_json("/api/devices/SIM-0000042/coefficients")
        .await;
    assert_eq!(status, 200, "{json}");
    assert_eq!(json, view, "the API and the CLI agree");
    let (status, json) = server
        .get_json("/api/devices/SIM-0000050/coefficients")
        .await;
    assert_eq!(status, 200, "{json}");
    assert_eq!(json["accelerometer"]["run_id"], json["run_id"]);
    assert_eq!(json["gyro"]["run_id"], json["run_id"]);
    let (status, page) = server.get("/devices/SIM-0000050").await;
    assert_eq!(status, 200);
    assert!(page.contains("SIM-0000050"));
    drop(server);

    let append = strapcal()
        .args(["dev", "populate", "--devices", "3", "--append", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        append.status.success(),
        "{}",
        String::from_utf8_lossy(&append.stderr)
    );
    assert_eq!(count(&store, "devices").await, 54);
    assert!(store.device_exists(&serial("SIM-0000053")).await.unwrap());
}
