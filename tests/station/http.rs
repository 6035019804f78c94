//! HTTP tests over a real socket: `serve` on 127.0.0.1:0, requests with reqwest.

use std::time::Duration;

use serde_json::Value;
use strapcal::http::{AppState, serve};
use strapcal::storage::{RunOutcome, Store};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::fixtures::{coefficient_set, device, measurement, new_run};

/// A running server; cancelled when dropped.
pub(crate) struct Server {
    pub(crate) base: String,
    shutdown: CancellationToken,
    task: Option<JoinHandle<std::io::Result<()>>>,
    pub(crate) client: reqwest::Client,
}

impl Server {
    pub(crate) async fn start(store: Store) -> Server {
        Self::start_with(AppState::new(store)).await
    }

    /// A server over `state` (e.g. with `[http]` settings or a login limiter of its own).
    pub(crate) async fn start_with(state: AppState) -> Server {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let shutdown = CancellationToken::new();
        let task = tokio::spawn(serve(listener, state, shutdown.clone()));
        Server {
            base,
            shutdown,
            task: Some(task),
            client: reqwest::Client::new(),
        }
    }

    /// Shuts the server down and waits until it has stopped.
    pub(crate) async fn stop(&mut self) {
        self.shutdown.cancel();
        if let Some(task) = self.task.take() {
            task.await
                .expect("server task")
                .expect("server stopped cleanly");
        }
    }

    /// The absolute URL of `path`.
    pub(crate) fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub(crate) async fn get(&self, path: &str) -> (u16, String) {
        let response = self
            .client
            .get(format!("{}{path}", self.base))
            .send()
            .await
            .unwrap();
        let status = response.status().as_u16();
        (status, response.text().await.unwrap())
    }

    pub(crate) async fn get_json(&self, path: &str) -> (u16, Value) {
        let (status, body) = self.get(path).await;
        let json = serde_json::from_str(&body)
            .unwrap_or_else(|e| panic!("GET {path}: body is not JSON ({e}): {body}"));
        (status, json)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shutdown.cancel();
    }
}

/// SB-001 with a passed run then a failed one; SB-002 known but never calibrated.
/// Returns the store and the passed run's id.
pub(crate) async fn seeded_store(operator: &str, reason: &str) -> (Store, i64) {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device("SB-001")).await.unwrap();
    store.upsert_device(&device("SB-002")).await.unwrap();
    let passed = store.begin_run(&new_run("SB-001", operator)).await.unwrap();
    store
        .add_measurements(passed, &[measurement("offset", "pass")])
        .await
        .unwrap();
    let set = coefficient_set(1.25e-4, 1.0000123);
    store
        .finish_run(passed, RunOutcome::Passed(set))
        .await
        .unwrap();
    let failed = store.begin_run(&new_run("SB-001", operator)).await.unwrap();
    let outcome = RunOutcome::Failed {
        reason: reason.into(),
    };
    store.finish_run(failed, outcome).await.unwrap();
    (store, passed)
}

fn keys(value: &Value) -> Vec<&str> {
    let mut keys: Vec<&str> = value
        .as_object()
        .expect("a JSON object")
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort_unstable();
    keys
}

#[tokio::test]
async fn coefficients_json_has_exactly_the_contract_keys() {
    let (store, passed) = seeded_store("ada", "offset out of limits").await;
    let server = Server::start(store).await;

    let (status, json) = server.get_json("/api/devices/SB-001/coefficients").await;
    assert_eq!(status, 200);
    assert_eq!(
        keys(&json),
        [
            "accelerometer",
            "acceptance",
            "calibrated_at",
            "channels",
            "gyro",
            "model",
            "nvm",
            "run_id",
            "serial",
            "thermal"
        ]
    );
    assert_eq!(json["accelerometer"], Value::Null);
    assert_eq!(json["thermal"], Value::Null);
    assert_eq!(json["model"], Value::Null, "no model was written");
    assert_eq!(json["acceptance"], Value::Null, "never tested");
    assert_eq!(json["gyro"], Value::Null);
    assert_eq!(
        json["nvm"],
        Value::Null,
        "no run of these fixtures wrote the NVM"
    );
    assert_eq!(json["serial"], "SB-001");
    assert_eq!(json["run_id"], passed);
    let channels = json["channels"].as_array().unwrap();
    assert_eq!(channels.len(), 2);
    assert_eq!(
        keys(&channels[0]),
        ["gain", "gain_u", "index", "name", "offset_u_v", "offset_v"]
    );
    assert_eq!(channels[1]["index"], 1);
    assert_eq!(channels[1]["offset_v"], 2.5e-4);
}

#[tokio::test]
async fn unknown_and_uncalibrated_devices_are_distinct_404s() {
    let (store, _) = seeded_store("ada", "x").await;
    let server = Server::start(store).await;

    let (status, json) = server.get_json("/api/devices/NOBODY/coefficients").await;
    assert_eq!(status, 404);
    assert_eq!(json["error"], "no device with serial NOBODY");
    let (status, json) = server.get_json("/api/devices/SB-002/coefficients").await;
    assert_eq!(status, 404);
    let message = json["error"].as_str().unwrap();
    assert!(message.contains("SB-002") && message.contains("no current coefficients"));
    let (status, json) = server.get_json("/api/devices/NOBODY/runs").await;
    assert_eq!(status, 404);
    assert_eq!(json["error"], "no device with serial NOBODY");
    let (status, _) = server.get("/devices/NOBODY").await;
    assert_eq!(status, 404);
}

#[tokio::test]
async fn invalid_serial_in_url_is_400_naming_the_problem() {
    let server = Server::start(Store::open_in_memory().await.unwrap()).await;
    let long = "x".repeat(65);
    let cases = [
        ("bad%20serial", "' '"),
        (long.as_str(), "65 characters"),
        ("a%2Fb", "'/'"),
    ];
    for (serial, problem) in cases {
        for path in [
            format!("/api/devices/{serial}/coefficients"),
            format!("/api/devices/{serial}/runs"),
            format!("/devices/{serial}"),
        ] {
            let (status, json) = server.get_json(&path).await;
            assert_eq!(status, 400, "GET {path}");
            let message = json["error"].as_str().unwrap();
            assert!(message.contains("invalid serial"), "{path}: {message}");
            assert!(message.contains(problem), "{path}: {message}");
        }
    }
}

#[tokio::test]
async fn runs_endpoint_lists_history_newest_first() {
    let (store, passed) = seeded_store("ada", "offset out of limits").await;
    let server = Server::start(store).await;

    let (status, json) = server.get_json("/api/devices/SB-001/runs").await;
    assert_eq!(status, 200);
    let runs = json.as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(
        keys(&runs[0]),
        [
            "board",
            "coefficient_set_id",
            "ended_at",
            "failed_measurements",
            "id",
            "is_current",
            "measurements",
            "nvm_state",
            "operator",
            "procedure",
            "reason",
            "reference_certificate",
            "reference_instrument",
            "reference_u_v",
            "reference_value_v",
            "sensor_sets",
            "serial",
            "software_version",
            "started_at",
            "station_id",
            "status",
        ]
    );
    assert_eq!(runs[0]["status"], "failed");
    assert_eq!(runs[0]["reason"], "offset out of limits");
    assert_eq!(runs[1]["id"], passed);
    assert_eq!(runs[1]["status"], "passed");
    assert_eq!(runs[1]["is_current"], true);
    assert_eq!(runs[1]["measurements"], 1);
    assert_eq!(runs[1]["sensor_sets"], Value::Array(vec![]));
    let (status, json) = server.get_json("/api/devices/SB-002/runs").await;
    assert_eq!((status, json), (200, Value::Array(vec![])));
}

#[tokio::test]
async fn run_detail_endpoint_and_its_errors() {
    let (store, passed) = seeded_store("ada", "x").await;
    let server = Server::start(store).await;

    let (status, json) = server.get_json(&format!("/api/runs/{passed}")).await;
    assert_eq!(status, 200);
    assert_eq!(
        keys(&json),
        [
            "accelerometer",
            "coefficients",
            "config_toml",
            "events",
            "gyro",
            "measurements",
            "run"
        ]
    );
    assert_eq!(json["run"]["id"], passed);
    assert_eq!(json["measurements"][0]["verdict"], "pass");
    assert_eq!(json["coefficients"]["run_id"], passed);
    for bad in ["abc", "-1", "0", "1.5"] {
        let (status, json) = server.get_json(&format!("/api/runs/{bad}")).await;
        assert_eq!(status, 400, "run id {bad}");
        assert!(json["error"].as_str().unwrap().contains("run id"));
    }
    let (status, json) = server.get_json("/api/runs/9999").await;
    assert_eq!(status, 404);
    assert_eq!(json["error"], "no run with id 9999");
}

#[tokio::test]
async fn devices_endpoint_lists_every_device() {
    let (store, passed) = seeded_store("ada", "x").await;
    let server = Server::start(store).await;

    let (status, json) = server.get_json("/api/devices").await;
    assert_eq!(status, 200);
    assert_eq!(json["next"], Value::Null, "{json}");
    let devices = json["devices"].as_array().unwrap();
    assert_eq!(devices.len(), 2);
    assert_eq!(
        keys(&devices[0]),
        [
            "current_run_id",
            "firmware_version",
            "first_seen",
            "last_run_at",
            "last_status",
            "nvm",
            "runs",
            "serial"
        ]
    );
    assert_eq!(devices[0]["serial"], "SB-001");
    assert_eq!(devices[0]["current_run_id"], passed);
    assert_eq!(devices[0]["last_status"], "failed");
    assert_eq!(devices[1]["current_run_id"], Value::Null);
}

#[tokio::test]
async fn unknown_route_is_404_json() {
    let server = Server::start(Store::open_in_memory().await.unwrap()).await;
    let (status, json) = server.get_json("/no/such/page").await;
    assert_eq!(status, 404);
    assert!(json["error"].as_str().unwrap().contains("/no/such/page"));
}

/// A plot URL that does not percent-decode to UTF-8 was answered with axum's plain-text
/// 400 instead of the API's JSON error (found writing the `http_extract` fuzz target).
#[tokio::test]
async fn undecodable_plot_path_is_400_json() {
    let server = Server::start(Store::open_in_memory().await.unwrap()).await;
    let (status, body) = server.get("/runs/1/allan/%FF.svg").await;
    assert_eq!(status, 400, "{body}");
    let json: Value = serde_json::from_str(&body).unwrap_or_else(|e| panic!("{e}: {body:?}"));
    assert!(
        json["error"].as_str().unwrap().contains("in the URL"),
        "{json}"
    );
}

#[tokio::test]
async fn page_shows_serials_coefficients_and_history() {
    let (store, passed) = seeded_store("ada", "offset out of limits").await;
    let server = Server::start(store).await;

    // The overview: status counts, the search box, the most recent runs.
    let (status, page) = server.get("/").await;
    assert_eq!(status, 200);
    assert!(
        page.contains("2 device(s) · 2 run(s) · 0 running now"),
        "{page}"
    );
    assert!(page.contains("<form class=\"search\" method=\"get\" action=\"/devices\""));
    assert!(page.contains("/devices/SB-001") && !page.contains("SB-002"));
    assert!(page.contains("status-passed") && page.contains("status-failed"));
    assert!(page.contains("offset out of limits"));
    assert!(page.contains(&format!("href=\"/runs/{passed}\"")));
    // The device list has both.
    let (status, list) = server.get("/devices").await;
    assert_eq!(status, 200);
    assert!(list.contains("/devices/SB-001") && list.contains("/devices/SB-002"));
    let (status, device_page) = server.get("/devices/SB-001").await;
    assert_eq!(status, 200);
    assert!(device_page.contains("+250.000") && !device_page.contains("SB-002"));
    // Channel ay: offset 250 µV ± 1.5 µV, gain 1.0000123 = +12.30 ppm ± 3.00 ppm.
    for value in ["+250.000", "1.500", "1.0000123", "+12.30", "3.00"] {
        assert!(device_page.contains(value), "page lacks {value}");
    }
    assert!(device_page.contains("offset (µV)") && device_page.contains("(ppm)"));
    assert!(device_page.contains("offset out of limits"));
}

#[tokio::test]
async fn page_escapes_text_from_the_database() {
    let (store, _) = seeded_store("<script>alert(1)</script>", "limit <b>&</b> exceeded").await;
    let server = Server::start(store).await;

    let (status, page) = server.get("/").await;
    assert_eq!(status, 200);
    assert!(!page.contains("<script>") && !page.contains("<b>"));
    // The template engine also escapes "/" (as &#x2f;).
    assert!(page.contains("&lt;script&gt;alert(1)&lt;"), "{page}");
    assert!(page.contains("limit &lt;b&gt;&amp;&lt;"), "{page}");
    let (_, device_page) = server.get("/devices/SB-001").await;
    assert!(!device_page.contains("<script>") && !device_page.contains("<b>"));
    assert!(device_page.contains("&lt;script&gt;alert(1)&lt;"));
}

#[tokio::test]
async fn style_sheet_is_served_as_css() {
    let server = Server::start(Store::open_in_memory().await.unwrap()).await;
    let response = server
        .client
        .get(format!("{}/static/style.css", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status().as_u16(), 200);
    let content_type = response.headers()["content-type"]
        .to_str()
        .unwrap()
        .to_owned();
    assert!(content_type.starts_with("text/css"));
    assert!(response.text().await.unwrap().contains(".status-failed"));
}

#[tokio::test]
async fn serve_returns_when_the_token_is_cancelled() {
    let mut server = Server::start(Store::open_in_memory().await.unwrap()).await;
    let (status, _) = server.get("/api/devices").await;
    assert_eq!(status, 200);

    server.shutdown.cancel();
    let task = server.task.take().unwrap();
    let result = tokio::time::timeout(Duration::from_secs(5), task)
        .await
        .expect("serve returns within 5 s of cancellation")
        .expect("serve task did not panic");
    assert!(result.is_ok());
}
