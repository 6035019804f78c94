//! Every query the HTTP server issues uses an index (issue 11): the server runs on loopback
//! over a station database with channel runs and a noise run, every route is requested, each
//! SQL statement sqlx logs is captured, and `EXPLAIN QUERY PLAN` of each must not scan a
//! table that grows with the station's history.
//!
//! A test binary of its own: the capture is a process-wide tracing subscriber (sqlx runs its
//! SQLite connections on worker threads), so no other test may share the process.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use serde_json::json;
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{ConnectOptions, Row};
use strapcal::auth::{Role, format_token, new_token_secret, sha256};
use strapcal::http::{AppState, serve};
use strapcal::storage::{RunOutcome, Store};
use tokio_util::sync::CancellationToken;
use tracing::field::{Field, Visit};
use tracing_subscriber::layer::{Context, SubscriberExt};

#[path = "station/fixtures.rs"]
mod fixtures;

/// Tables whose rows grow with devices and runs: a plan must never scan one of them.
const GROWING: &[&str] = &[
    "devices",
    "runs",
    "measurements",
    "run_events",
    "coefficient_sets",
    "coefficients",
    "current_coefficients",
    "sensor_sets",
    "sensor_parameters",
    "current_sensor_sets",
    "sensor_set_channel_sets",
    "sensor_segments",
    "noise_recordings",
    "noise_chunks",
    "noise_channels",
    "noise_curve_points",
    "noise_terms",
    "certificate_signoffs",
];

/// Partial indexes whose size does not grow with the history (runs running now).
const BOUNDED_INDEXES: &[&str] = &["runs_running"];

/// Records the SQL of every `sqlx::query` event.
#[derive(Clone, Default)]
struct Statements(Arc<Mutex<Vec<String>>>);

struct SqlVisitor {
    summary: String,
    statement: String,
}

impl Visit for SqlVisitor {
    fn record_str(&mut self, field: &Field, value: &str) {
        match field.name() {
            "summary" => self.summary = value.to_owned(),
            "db.statement" => self.statement = value.to_owned(),
            _ => {}
        }
    }
    fn record_debug(&mut self, _: &Field, _: &dyn std::fmt::Debug) {}
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for Statements {
    fn on_event(&self, event: &tracing::Event<'_>, _: Context<'_, S>) {
        if event.metadata().target() != "sqlx::query" {
            return;
        }
        let mut visitor = SqlVisitor {
            summary: String::new(),
            statement: String::new(),
        };
        event.record(&mut visitor);
        // sqlx logs the whole text only when it is longer than its 4-word summary.
        let sql = if visitor.statement.trim().is_empty() {
            visitor.summary
        } else {
            visitor.statement
        };
        self.0.lock().unwrap().push(sql.trim().to_owned());
    }
}

/// The station database the routes read: two devices with channel runs (one passed, one
/// failed) and a noise run through the real binary.
async fn station(dir: &std::path::Path) -> (std::path::PathBuf, i64, i64, i64) {
    let db = dir.join("station.db");
    let config = dir.join("station.toml");
    std::fs::write(&config, "[noise]\nduration_s = 2.0\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_strapcal"))
        .args(["calibrate", "--mock", "--serial", "QP-NOISE", "--quiet"])
        .args(["--procedure", "noise", "--config"])
        .arg(&config)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let store = Store::open(&db).await.unwrap();
    store
        .upsert_device(&fixtures::device("QP-1"))
        .await
        .unwrap();
    let passed = store
        .begin_run(&fixtures::new_run("QP-1", "ada"))
        .await
        .unwrap();
    store
        .add_measurements(passed, &[fixtures::measurement("offset", "pass")])
        .await
        .unwrap();
    let set = fixtures::coefficient_set(1e-4, 1.00001);
    store
        .finish_run(passed, RunOutcome::Passed(set))
        .await
        .unwrap();
    let failed = store
        .begin_run(&fixtures::new_run("QP-1", "ada"))
        .await
        .unwrap();
    let outcome = RunOutcome::Failed { reason: "x".into() };
    store.finish_run(failed, outcome).await.unwrap();
    let mut conn = SqliteConnectOptions::new()
        .filename(&db)
        .connect()
        .await
        .unwrap();
    let noise: i64 = sqlx::query_scalar("SELECT id FROM runs WHERE procedure = 'noise'")
        .fetch_one(&mut conn)
        .await
        .unwrap();
    store.close().await;
    (db, passed, failed, noise)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_query_of_the_server_uses_an_index() {
    let dir = tempfile::tempdir().unwrap();
    let (db, passed, failed, noise) = station(dir.path()).await;

    let statements = Statements::default();
    let subscriber = tracing_subscriber::registry()
        .with(statements.clone())
        .with(
            tracing_subscriber::filter::Targets::new()
                .with_target("sqlx::query", tracing::Level::TRACE),
        );
    tracing::subscriber::set_global_default(subscriber).unwrap();

    let store = Store::open(&db).await.unwrap();
    // An engineer with a session and a token, and a note: the authenticated routes read too.
    let serial = fixtures::serial("QP-1");
    store
        .add_device_note(&serial, "bracket replaced", "cli:test")
        .await
        .unwrap();
    let phc = "$argon2id$v=19$m=19456,t=2,p=1$c2FsdHNhbHRzYWx0$2vRgUKK7kfMhrydV+/tcTKlyU5ONHiHeEpxTi6SkCKM";
    store
        .add_user("eng", Role::Engineer, phc, "cli:test")
        .await
        .unwrap();
    let session_id = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef";
    let expires = chrono::Utc::now() + chrono::Duration::hours(1);
    store
        .create_session(
            &sha256(session_id.as_bytes()),
            "eng",
            session_id,
            expires,
            json!({}),
        )
        .await
        .unwrap();
    let secret = new_token_secret().unwrap();
    let token_id = store
        .create_token(Role::Engineer, "qp", &sha256(secret.as_bytes()), "cli:test")
        .await
        .unwrap();
    let token = format_token(token_id, &secret);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let shutdown = CancellationToken::new();
    let server = tokio::spawn(serve(listener, AppState::new(store), shutdown.clone()));
    statements.0.lock().unwrap().clear();
    let client = reqwest::Client::new();
    let paths = [
        "/".to_owned(),
        "/devices".into(),
        "/devices?q=qp-&limit=1".into(),
        "/devices?q=qp&after=QP-1".into(),
        "/devices/QP-1".into(),
        "/devices/qp-1".into(),
        "/devices/NOPE".into(),
        "/api/devices".into(),
        "/api/devices?limit=1&after=QP-1".into(),
        "/api/devices?q=QP-N".into(),
        "/api/devices/QP-1/coefficients".into(),
        "/api/devices/qp-noise/coefficients".into(),
        "/api/devices/NOPE/coefficients".into(),
        "/api/devices/QP-1/runs".into(),
        "/api/devices/NOPE/runs".into(),
        format!("/api/runs/{passed}"),
        "/api/runs/999".into(),
        format!("/api/runs/{noise}/noise"),
        format!("/runs/{noise}/noise"),
        format!("/runs/{noise}/allan/ax.svg"),
        format!("/runs/{passed}"),
        format!("/runs/{noise}"),
        "/runs/999".into(),
        format!("/runs/{passed}/samples.csv"),
        format!("/runs/{passed}/segments.csv"),
        format!("/runs/{passed}/residuals/accelerometer.svg"),
        format!("/runs/{passed}/residuals/gyro.svg"),
        "/devices/QP-1/drift/offset.ax.svg".into(),
        "/devices/QP-1/drift/gain.ay.svg".into(),
        "/devices/QP-1/drift/accelerometer.b_x.svg".into(),
        "/devices/QP-1/drift/gyro.M_xy.svg".into(),
        format!("/devices/QP-1/compare?a={passed}&b={passed}"),
        "/api/devices/QP-1/notes".into(),
        "/api/audit".into(),
        "/api/audit?after=1&limit=2".into(),
        "/api/session".into(),
        "/login".into(),
        format!("/runs/{passed}/certificate"),
        format!("/runs/{passed}/certificate.pdf"),
        format!("/api/runs/{passed}/certificate"),
        format!("/api/runs/{failed}/certificate"),
        format!("/api/runs/{noise}/certificate"),
        "/api/runs/999/certificate".into(),
    ];
    let cookie = format!("strapcal_session={session_id}");
    let bearer = format!("Bearer {token}");
    for path in &paths {
        for (name, value) in [
            ("x-none", ""),
            ("cookie", cookie.as_str()),
            ("authorization", bearer.as_str()),
        ] {
            let response = client
                .get(format!("{base}{path}"))
                .header(name, value)
                .send()
                .await
                .unwrap();
            let status = response.status();
            assert!(
                status.is_success()
                    || status.as_u16() == 404
                    || status.is_redirection()
                    || (name == "x-none" && matches!(status.as_u16(), 401 | 403)),
                "{path} with {name}: {status}"
            );
        }
    }
    let posted = client
        .post(format!("{base}/api/devices/QP-1/notes"))
        .header("authorization", &bearer)
        .json(&json!({ "text": "recalibrated" }))
        .send()
        .await
        .unwrap()
        .status();
    assert_eq!(posted.as_u16(), 201, "POST a note");
    let signed = client
        .post(format!("{base}/runs/{passed}/certificate/signoff"))
        .header("authorization", &bearer)
        .json(&json!({}))
        .send()
        .await
        .unwrap()
        .status();
    assert_eq!(signed.as_u16(), 200, "sign off a certificate");
    // Read again once signed (the sign-off row is read back with the certificate).
    let (page, pdf) = (
        format!("{base}/runs/{passed}/certificate"),
        format!("{base}/runs/{passed}/certificate.pdf"),
    );
    for url in [page, pdf] {
        let status = client.get(&url).send().await.unwrap().status();
        assert!(status.is_success(), "{url}: {status}");
    }
    shutdown.cancel();
    server.await.unwrap().unwrap();

    let captured: BTreeSet<String> = statements
        .0
        .lock()
        .unwrap()
        .iter()
        .filter(|sql| {
            let head = sql.trim_start().to_ascii_uppercase();
            head.starts_with("SELECT") || head.starts_with("WITH")
        })
        .cloned()
        .collect();
    assert!(
        captured.len() >= 10,
        "too few statements captured: {captured:#?}"
    );

    // The run page's, the drift plots' and the stale flag's statements are among them.
    for needle in [
        "JOIN sensor_parameters p ON p.set_id = s.id",
        "JOIN coefficients c ON c.set_id = cs.id",
        "FROM sensor_segments WHERE run_id = ?",
        "LEFT JOIN sensor_set_channel_sets fit",
    ] {
        assert!(
            captured.iter().any(|sql| sql.contains(needle)),
            "no statement with {needle:?} captured"
        );
    }

    let mut explain = SqliteConnectOptions::new()
        .filename(&db)
        .read_only(true)
        .connect()
        .await
        .unwrap();
    let mut scans = Vec::new();
    for sql in &captured {
        let rows = sqlx::query(sqlx::AssertSqlSafe(format!("EXPLAIN QUERY PLAN {sql}")))
            .fetch_all(&mut explain)
            .await
            .unwrap_or_else(|e| panic!("EXPLAIN of {sql}: {e}"));
        let has_limit = sql.to_ascii_uppercase().contains("LIMIT");
        for row in rows {
            let detail: String = row.get("detail");
            if let Some(problem) = scan_problem(&detail, has_limit) {
                scans.push(format!("{problem}\n  plan: {detail}\n  sql: {sql}"));
            }
        }
    }
    assert!(
        scans.is_empty(),
        "full scans of growing tables:\n{}",
        scans.join("\n\n")
    );
}

/// Why a plan step is a full scan of a growing table, if it is one. A scan that walks an
/// index in order under a `LIMIT` is bounded by the limit; a scan of a bounded partial
/// index is bounded by its predicate.
fn scan_problem(detail: &str, has_limit: bool) -> Option<String> {
    let rest = detail.strip_prefix("SCAN ")?;
    // A table-valued function (`json_each(?)`) walks its argument, not a table.
    if rest.contains("VIRTUAL TABLE") {
        return None;
    }
    let table = rest.split_whitespace().next()?;
    let alias_of = |name: &str| GROWING.iter().find(|t| **t == name).copied();
    // Plans name the alias; map the common ones back to their tables.
    let table = match table {
        "d" | "devices" => "devices",
        "r" | "n" | "latest" | "sr" | "runs" => "runs",
        "m" | "measurements" => "measurements",
        "cs" | "coefficient_sets" => "coefficient_sets",
        "cc" | "current_coefficients" => "current_coefficients",
        "o" | "g" | "coefficients" => "coefficients",
        "s" | "ss" | "sensor_sets" => "sensor_sets",
        "p" | "sensor_parameters" => "sensor_parameters",
        "fcs" => "coefficient_sets",
        "fit" | "sensor_set_channel_sets" => "sensor_set_channel_sets",
        "c" | "cur" | "current_sensor_sets" => "current_sensor_sets",
        other => alias_of(other).unwrap_or(other),
    };
    if !GROWING.contains(&table) {
        return None;
    }
    if BOUNDED_INDEXES
        .iter()
        .any(|i| rest.contains(&format!("INDEX {i}")))
    {
        return None;
    }
    if has_limit && rest.contains("USING") && rest.contains("INDEX") {
        return None;
    }
    Some(format!("scan of {table}"))
}

#[test]
fn the_scan_rule_catches_what_it_must() {
    assert!(scan_problem("SCAN d", false).is_some());
    assert!(
        scan_problem(
            "SCAN d USING COVERING INDEX devices_by_serial_nocase",
            false
        )
        .is_some()
    );
    assert!(scan_problem("SCAN cc", true).is_some());
    assert!(scan_problem("SCAN r USING INDEX runs_by_start", true).is_none());
    assert!(scan_problem("SCAN runs USING COVERING INDEX runs_running", false).is_none());
    assert!(
        scan_problem(
            "SEARCH d USING INDEX devices_by_serial_nocase (<expr>>? AND <expr><?)",
            false
        )
        .is_none()
    );
    assert!(scan_problem("SCAN json_each", false).is_none());
    assert!(scan_problem("SCAN p VIRTUAL TABLE INDEX 1:", false).is_none());
    assert!(scan_problem("SCAN p", false).is_some());
}
