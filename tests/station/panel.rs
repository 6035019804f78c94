//! The operator panel over a real loopback socket (the browser itself is driven in
//! `tests/browser/`): starting runs behind the operator role, following them over
//! server-sent events, answering prompts, Repeat, abort, the serial cross-check, the audit
//! rows, bad requests, and the event stream ending on shutdown.

use std::time::{Duration, Instant};

use reqwest::header::AUTHORIZATION;
use serde_json::{Value, json};
use strapcal::auth::Role;
use strapcal::config::{Config, StationConfig};
use strapcal::http::AppState;
use strapcal::panel::PanelSettings;
use strapcal::storage::{RunStatus, Store};

use crate::fixtures::serial;
use crate::http::Server;
use crate::support::{file_store, quick_config};

/// How long a run of the quick configuration may take here before a test gives up.
const RUN_TIMEOUT: Duration = Duration::from_secs(120);

/// The quick configuration, 1 s dwells, and a board of its own (`mock:seed=3,serial=T-3`).
fn panel_config() -> Config {
    let mut station: StationConfig = quick_config().station;
    station.sensors.dwell_s = 1.0;
    station.boards = vec!["mock:seed=3,serial=T-3".to_owned()];
    Config::from_station(station).expect("valid configuration")
}

/// A panel server over a fresh file store, and its store.
async fn panel_station() -> (tempfile::TempDir, Server, Store) {
    let (dir, store) = file_store().await;
    let state = AppState::new(store.clone()).with_panel(PanelSettings {
        configs: vec![("quick".to_owned(), panel_config())],
        terminal_prompts: false,
    });
    (dir, Server::start_with(state).await, store)
}

/// A bearer token with `role` (`Authorization` header value).
async fn bearer(store: &Store, role: Role) -> String {
    format!("Bearer {}", crate::auth::token(store, role).await.1)
}

async fn post(server: &Server, token: Option<&str>, path: &str, body: Value) -> (u16, Value) {
    let mut request = server.client.post(server.url(path)).json(&body);
    if let Some(token) = token {
        request = request.header(AUTHORIZATION, token);
    }
    let response = request.send().await.unwrap();
    let status = response.status().as_u16();
    (status, response.json().await.unwrap_or(Value::Null))
}

/// The panel's server-sent events, one `snapshot` at a time.
struct Events {
    response: reqwest::Response,
    buffer: String,
    /// The newest snapshot received.
    latest: Value,
}

impl Events {
    async fn open(server: &Server) -> Events {
        let response = server
            .client
            .get(server.url("/api/panel/events"))
            .send()
            .await
            .unwrap();
        assert_eq!(response.status(), 200);
        let kind = response.headers()["content-type"].to_str().unwrap();
        assert!(kind.starts_with("text/event-stream"), "{kind}");
        Events {
            response,
            buffer: String::new(),
            latest: Value::Null,
        }
    }

    /// The next snapshot; `None` when the stream ended.
    async fn next(&mut self) -> Option<Value> {
        loop {
            if let Some(end) = self.buffer.find("\n\n") {
                let event: String = self.buffer.drain(..end + 2).collect();
                let data: String = event
                    .lines()
                    .filter_map(|l| l.strip_prefix("data: "))
                    .collect();
                if event.lines().any(|l| l == "event: snapshot") {
                    self.latest = serde_json::from_str(&data).expect("snapshot JSON");
                    return Some(self.latest.clone());
                }
                continue;
            }
            let chunk = self.response.chunk().await.ok()??;
            self.buffer.push_str(&String::from_utf8_lossy(&chunk));
        }
    }

    /// Live run `id` in the newest snapshot, or in the first after it, that satisfies
    /// `done` (the stream sends a snapshot only when something changes).
    async fn until(&mut self, id: u64, mut done: impl FnMut(&Value) -> bool) -> Value {
        let deadline = Instant::now() + RUN_TIMEOUT;
        let mut snapshot = self.latest.clone();
        loop {
            if let Some(run) = snapshot["runs"]
                .as_array()
                .into_iter()
                .flatten()
                .find(|r| r["id"] == id)
                && done(run)
            {
                return run.clone();
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let Ok(next) = tokio::time::timeout(left, self.next()).await else {
                panic!(
                    "live run {id} did not get there in {RUN_TIMEOUT:?}; last seen: {}",
                    self.latest
                );
            };
            snapshot = next.expect("the stream stays open");
        }
    }
}

/// Starts `body` as `token`'s caller: the live run's id (the start must be accepted).
async fn start(server: &Server, token: &str, body: Value) -> u64 {
    let (status, started) = post(server, Some(token), "/api/panel/runs", body).await;
    assert_eq!(status, 201, "{started}");
    started["id"].as_u64().unwrap()
}

fn start_body(procedure: &str, rig: &str, serial: &str) -> Value {
    json!({ "board": "sim", "procedure": procedure, "rig": rig, "serial": serial })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_operators_start_runs() {
    let (_dir, server, store) = panel_station().await;
    let body = start_body("channels", "auto", "P-1");
    let (status, error) = post(&server, None, "/api/panel/runs", body.clone()).await;
    assert_eq!(status, 401, "{error}");
    let viewer = bearer(&store, Role::Viewer).await;
    let (status, error) = post(&server, Some(&viewer), "/api/panel/runs", body.clone()).await;
    assert_eq!(status, 403, "{error}");
    assert!(
        error["error"].as_str().unwrap().contains("operator"),
        "{error}"
    );
    let (status, _) = post(&server, Some("Bearer sct_1_wrong"), "/api/panel/runs", body).await;
    assert_eq!(status, 401);
    // Nobody started anything: the panel is empty and the audit has no start.
    let (_, panel) = server.get("/api/panel").await;
    let panel: Value = serde_json::from_str(&panel).unwrap();
    assert_eq!(panel["runs"], json!([]));
    let audit = store.audit(0, 100).await.unwrap();
    assert!(audit.iter().all(|a| a.action != "panel.start"));
    // The page tells an anonymous visitor to log in instead of offering the form.
    let (status, page) = server.get("/panel").await;
    assert_eq!(status, 200);
    assert!(page.contains("id=\"start-refused\"") && !page.contains("id=\"start\""));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_prompted_run_is_answered_from_the_panel_and_passes_live() {
    let (_dir, server, store) = panel_station().await;
    let operator = bearer(&store, Role::Operator).await;
    let mut events = Events::open(&server).await;
    let id = start(&server, &operator, start_body("full", "prompt", "P-7")).await;
    let mut answered = 0;
    let mut repeated = false;
    let mut progress_seen = false;
    let mut last_seq = 0;
    let run = loop {
        let run = events
            .until(id, |r| {
                r["prompt"].is_object()
                    || !matches!(r["state"].as_str(), Some("running" | "starting"))
            })
            .await;
        if run["state"] != "running" && run["state"] != "starting" {
            break run;
        }
        if run["step_total"].as_u64().unwrap_or(0) > 0 {
            progress_seen = true;
        }
        let prompt = &run["prompt"];
        let seq = prompt["seq"].as_u64().unwrap();
        assert!(seq > last_seq, "questions are numbered in order");
        last_seq = seq;
        if prompt["kind"] == "position" {
            let (status, svg) = server
                .get(&format!("/panel/runs/{id}/prompt/{seq}.svg"))
                .await;
            assert_eq!(status, 200);
            assert!(svg.starts_with("<svg") && svg.contains("+Z") && svg.contains("up"));
        }
        // The first question is asked again once (Repeat), then answered.
        let answer = if repeated { "continue" } else { "repeat" };
        let (status, reply) = post(
            &server,
            Some(&operator),
            &format!("/api/panel/runs/{id}/answer"),
            json!({ "prompt": seq, "answer": answer }),
        )
        .await;
        assert_eq!(status, 200, "{reply}");
        if !repeated {
            repeated = true;
            let again = events
                .until(id, |r| r["prompt"]["seq"].as_u64().is_some_and(|s| s > seq))
                .await;
            assert_eq!(again["prompt"]["condition"], prompt["condition"]);
            // The question answered is closed: answering it again is a conflict.
            let (status, _) = post(
                &server,
                Some(&operator),
                &format!("/api/panel/runs/{id}/answer"),
                json!({ "prompt": seq, "answer": "continue" }),
            )
            .await;
            assert_eq!(status, 409);
            continue;
        }
        answered += 1;
        // The answered question leaves the page before the next is asked.
        events
            .until(id, |r| r["prompt"]["seq"].as_u64() != Some(seq))
            .await;
    };
    assert_eq!(run["state"], "passed", "{run}");
    assert!(
        answered >= 6,
        "a full calibration asks for positions and rates: {answered}"
    );
    assert!(progress_seen || run["steps_begun"].as_u64().unwrap() > 0);
    // The live channels of the last stream: the six sensors and the two temperature
    // channels recorded with them.
    assert!(run["channels"].as_array().unwrap().len() == 8, "{run}");
    assert!(run["event_count"].as_u64().unwrap() > 0);
    let run_id = run["run_id"].as_i64().expect("stored run");
    assert_eq!(run["serial"], "P-7");
    let stored = store.run_detail(run_id).await.unwrap().expect("stored");
    assert_eq!(stored.run.status, RunStatus::Passed);
    assert_eq!(stored.run.operator, "token:1");
    let current = store.current_coefficients(&serial("P-7")).await.unwrap();
    assert!(current.is_some_and(|c| c.accelerometer.is_some() && c.gyro.is_some()));
    let audit = store.audit(0, 1000).await.unwrap();
    assert_eq!(
        audit.iter().filter(|a| a.action == "panel.start").count(),
        1
    );
    assert_eq!(
        audit.iter().filter(|a| a.action == "panel.answer").count(),
        answered + 1
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_abort_from_the_panel_stores_the_run_aborted_with_nothing_current() {
    let (_dir, server, store) = panel_station().await;
    let operator = bearer(&store, Role::Operator).await;
    let mut events = Events::open(&server).await;
    let id = start(&server, &operator, start_body("full", "prompt", "P-8")).await;
    // Waiting at the first prompt (after the channel stage) is where it is aborted.
    events.until(id, |r| r["prompt"].is_object()).await;
    let viewer = bearer(&store, Role::Viewer).await;
    let path = format!("/api/panel/runs/{id}/abort");
    assert_eq!(post(&server, Some(&viewer), &path, json!({})).await.0, 403);
    assert_eq!(post(&server, None, &path, json!({})).await.0, 401);
    let (status, reply) = post(&server, Some(&operator), &path, json!({})).await;
    assert_eq!(status, 200, "{reply}");
    let run = events
        .until(id, |r| r["state"] != "running" && r["state"] != "starting")
        .await;
    assert_eq!(run["state"], "aborted", "{run}");
    assert!(
        run["message"]
            .as_str()
            .unwrap()
            .contains("aborted from the panel by token:")
    );
    let stored = store
        .run_detail(run["run_id"].as_i64().unwrap())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(stored.run.status, RunStatus::Aborted);
    assert!(
        store
            .current_coefficients(&serial("P-8"))
            .await
            .unwrap()
            .is_none()
    );
    // An ended run cannot be aborted again.
    assert_eq!(
        post(&server, Some(&operator), &path, json!({})).await.0,
        409
    );
    let audit = store.audit(0, 100).await.unwrap();
    assert!(audit.iter().any(|a| a.action == "panel.abort"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_serial_that_is_not_the_boards_stops_the_run_before_anything_is_stored() {
    let (_dir, server, store) = panel_station().await;
    let operator = bearer(&store, Role::Operator).await;
    let mut events = Events::open(&server).await;
    let id = start(
        &server,
        &operator,
        json!({ "board": "mock:seed=3,serial=T-3", "procedure": "channels", "serial": "T-4" }),
    )
    .await;
    let run = events.until(id, |r| r["state"] == "failed").await;
    let message = run["message"].as_str().unwrap();
    assert!(message.contains("identifies as T-3, not T-4"), "{message}");
    assert!(run["run_id"].is_null());
    assert!(store.device(&serial("T-3")).await.unwrap().is_none());
    let status = store.station_status().await.unwrap();
    assert_eq!((status.devices, status.runs), (0, 0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_start_requests_and_answers_are_refused_with_what_is_wrong() {
    let (_dir, server, store) = panel_station().await;
    let operator = bearer(&store, Role::Operator).await;
    let op = Some(operator.as_str());
    for (body, needle) in [
        (
            json!({ "board": "sim", "procedure": "bake" }),
            "procedure \"bake\"",
        ),
        (start_body("channels", "auto", ".."), "serial \"..\""),
        (
            json!({ "board": "sim", "procedure": "channels" }),
            "needs the serial",
        ),
        (
            json!({ "board": "mock:block=/etc/passwd", "procedure": "channels" }),
            "listed in a configuration",
        ),
        (
            json!({ "board": "serial:/etc/passwd", "procedure": "channels" }),
            "device under /dev/",
        ),
        (
            json!({ "board": "sim", "procedure": "channels", "serial": "A", "config": "x" }),
            "configuration \"x\"",
        ),
        (
            json!({ "board": "sim", "procedure": "channels", "serial": "A", "rig": "robot" }),
            "rig \"robot\"",
        ),
        (
            json!({ "board": "sim", "procedure": "channels", "extra": 1 }),
            "extra",
        ),
    ] {
        let (status, error) = post(&server, op, "/api/panel/runs", body.clone()).await;
        assert_eq!(status, 400, "{body}: {error}");
        let message = error["error"].as_str().unwrap();
        assert!(message.contains(needle), "{body}: {message}");
    }
    let (status, _) = post(&server, op, "/api/panel/runs/7/abort", json!({})).await;
    assert_eq!(status, 404);
    let (status, _) = post(&server, op, "/api/panel/runs/07/abort", json!({})).await;
    assert_eq!(status, 400);
    let (status, _) = post(
        &server,
        op,
        "/api/panel/runs/1/answer",
        json!({ "prompt": 1, "answer": "maybe" }),
    )
    .await;
    assert_eq!(status, 400);
    assert_eq!(server.get("/panel/runs/1/prompt/x.svg").await.0, 400);
    // The same board twice at once is a conflict.
    let body = json!({ "board": "mock:seed=3,serial=T-3", "procedure": "full", "rig": "prompt" });
    assert_eq!(
        post(&server, op, "/api/panel/runs", body.clone()).await.0,
        201
    );
    let (status, error) = post(&server, op, "/api/panel/runs", body).await;
    assert_eq!(status, 409, "{error}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutting_down_ends_the_event_streams_and_aborts_the_runs() {
    let (_dir, mut server, store) = panel_station().await;
    let operator = bearer(&store, Role::Operator).await;
    let mut events = Events::open(&server).await;
    let mut second = Events::open(&server).await;
    let id = start(&server, &operator, start_body("full", "prompt", "P-9")).await;
    let waiting = events.until(id, |r| r["prompt"].is_object()).await;
    // A second browser sees the same state.
    let same = second.until(id, |r| r["prompt"].is_object()).await;
    assert_eq!(same["prompt"]["seq"], waiting["prompt"]["seq"]);
    let begun = Instant::now();
    server.stop().await;
    let ended = tokio::time::timeout(Duration::from_secs(20), async {
        while events.next().await.is_some() {}
    })
    .await;
    assert!(ended.is_ok(), "the event stream ended on shutdown");
    assert!(begun.elapsed() < Duration::from_secs(20));
    let run_id = waiting["run_id"].as_i64().unwrap();
    let stored = store.run_detail(run_id).await.unwrap().unwrap();
    assert_eq!(stored.run.status, RunStatus::Aborted);
    assert!(stored.run.reason.unwrap().contains("shutting down"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_boards_run_at_once_each_on_its_own_card() {
    let (_dir, server, store) = panel_station().await;
    let operator = bearer(&store, Role::Operator).await;
    let mut events = Events::open(&server).await;
    let mut ids = Vec::new();
    for serial in ["P-21", "P-22", "P-23"] {
        let (status, started) = post(
            &server,
            Some(&operator),
            "/api/panel/runs",
            start_body("channels", "auto", serial),
        )
        .await;
        assert_eq!(status, 201, "{started}");
        ids.push(started["id"].as_u64().unwrap());
    }
    for (&id, sn) in ids.iter().zip(["P-21", "P-22", "P-23"]) {
        let run = events.until(id, |r| r["state"] == "passed").await;
        assert_eq!(run["serial"], sn);
        assert!(
            store
                .current_coefficients(&serial(sn))
                .await
                .unwrap()
                .is_some()
        );
    }
    let (_, panel) = server.get_json("/api/panel").await;
    assert_eq!(panel["runs"].as_array().unwrap().len(), 3);
}
