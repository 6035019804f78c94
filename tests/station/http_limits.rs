//! The HTTP defects measured at production scale (issue 11), each over a real loopback socket:
//! pagination and search, the bounded overview, serial and run-id rules, JSON 405, the
//! Host/Origin allowlist, security and cache headers, compression, overload answered 503,
//! and connections that cannot be held forever.

use std::time::{Duration, Instant};

use serde_json::Value;
use strapcal::auth::{self, Role};
use strapcal::config::HttpConfig;
use strapcal::http::AppState;
use strapcal::storage::{RunOutcome, StorageError, Store};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::fixtures::{coefficient_set, device, measurement, new_run};
use crate::http::{Server, seeded_store};

/// `n` devices `D-000`… each with one passed run, and `SIM-0001` with one passed run.
async fn many_devices(n: usize) -> Store {
    let store = Store::open_in_memory().await.unwrap();
    let mut serials: Vec<String> = (0..n).map(|i| format!("D-{i:03}")).collect();
    serials.push("SIM-0001".into());
    for serial in &serials {
        store.upsert_device(&device(serial)).await.unwrap();
        let run = store.begin_run(&new_run(serial, "ada")).await.unwrap();
        store
            .add_measurements(run, &[measurement("offset", "pass")])
            .await
            .unwrap();
        let set = coefficient_set(1e-4, 1.00001);
        store
            .finish_run(run, RunOutcome::Passed(set))
            .await
            .unwrap();
    }
    store
}

fn serials(page: &Value) -> Vec<String> {
    page["devices"]
        .as_array()
        .unwrap_or_else(|| panic!("not a device page: {page}"))
        .iter()
        .map(|d| d["serial"].as_str().unwrap().to_owned())
        .collect()
}

#[tokio::test]
async fn device_list_pages_by_keyset_with_a_default_and_a_maximum_limit() {
    let server = Server::start(many_devices(59).await).await;
    // Default page: 50 of the 60, and a cursor.
    let (status, first) = server.get_json("/api/devices").await;
    assert_eq!(status, 200);
    assert_eq!(serials(&first).len(), 50);
    assert_eq!(first["next"], "D-049");
    // Following `next` with ?limit=7 visits every device once, in order.
    let mut seen = Vec::new();
    let mut path = "/api/devices?limit=7".to_owned();
    loop {
        let (status, page) = server.get_json(&path).await;
        assert_eq!(status, 200, "{path}: {page}");
        let got = serials(&page);
        assert!(got.len() <= 7);
        seen.extend(got);
        match page["next"].as_str() {
            Some(next) => path = format!("/api/devices?limit=7&after={next}"),
            None => break,
        }
    }
    let mut expected: Vec<String> = (0..59).map(|i| format!("D-{i:03}")).collect();
    expected.push("SIM-0001".into());
    assert_eq!(seen, expected);
    // The cursor is also a Link header.
    let response = server
        .client
        .get(format!("{}/api/devices?limit=2", server.base))
        .send()
        .await
        .unwrap();
    let link = response.headers()["link"].to_str().unwrap().to_owned();
    assert_eq!(link, "</api/devices?limit=2&after=D-001>; rel=\"next\"");
    // Limits outside 1..=200, and non-canonical spellings, are refused.
    for bad in ["0", "201", "-1", "x", "+5", "05", "1e3"] {
        let (status, json) = server.get_json(&format!("/api/devices?limit={bad}")).await;
        assert_eq!(status, 400, "limit={bad}: {json}");
        assert!(json["error"].as_str().unwrap().contains("limit"), "{json}");
    }
    let (status, page) = server.get_json("/api/devices?limit=200").await;
    assert_eq!((status, serials(&page).len()), (200, 60));
}

#[tokio::test]
async fn serial_search_is_a_prefix_ignoring_case() {
    let server = Server::start(many_devices(30).await).await;
    let (status, page) = server.get_json("/api/devices?q=d-01").await;
    assert_eq!(status, 200);
    let expected: Vec<String> = (10..20).map(|i| format!("D-{i:03}")).collect();
    assert_eq!(serials(&page), expected);
    let (_, page) = server
        .get_json("/api/devices?q=d-01&limit=4&after=D-013")
        .await;
    assert_eq!(serials(&page), ["D-014", "D-015", "D-016", "D-017"]);
    assert_eq!(page["next"], "D-017");
    let (_, page) = server.get_json("/api/devices?q=sim").await;
    assert_eq!(serials(&page), ["SIM-0001"]);
    let (_, page) = server.get_json("/api/devices?q=zz").await;
    assert_eq!((serials(&page).len(), &page["next"]), (0, &Value::Null));
    for bad in ["a%20b", "%2F", "x*"] {
        let (status, _) = server.get_json(&format!("/api/devices?q={bad}")).await;
        assert_eq!(status, 400, "q={bad}");
    }
    // The search page shows the same, from the overview's form.
    let (status, html) = server.get("/devices?q=SIM-").await;
    assert_eq!(status, 200);
    assert!(html.contains("/devices/SIM-0001") && !html.contains("/devices/D-000"));
    let (_, html) = server.get("/devices?limit=5").await;
    assert!(
        html.contains("limit=5&amp;after=D-004\">next 5</a>"),
        "{html}"
    );
}

#[tokio::test]
async fn a_serial_in_another_case_finds_the_device() {
    let server = Server::start(many_devices(2).await).await;
    let (status, json) = server.get_json("/api/devices/sim-0001/coefficients").await;
    assert_eq!(status, 200, "{json}");
    assert_eq!(json["serial"], "SIM-0001");
    let (status, json) = server.get_json("/api/devices/Sim-0001/runs").await;
    assert_eq!((status, json.as_array().map(Vec::len)), (200, Some(1)));
    // The page redirects to the device's own spelling.
    let client = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap();
    let response = client
        .get(format!("{}/devices/sim-0001", server.base))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status().as_u16(), 308);
    assert_eq!(response.headers()["location"], "/devices/SIM-0001");
}

#[tokio::test]
async fn serials_differing_only_in_case_are_one_device() {
    let store = many_devices(0).await;
    let error = store.upsert_device(&device("sim-0001")).await.unwrap_err();
    assert!(
        matches!(error, StorageError::SerialCaseConflict { .. }),
        "{error}"
    );
    assert!(error.to_string().contains("SIM-0001"), "{error}");
    // The stored device is untouched and a re-upsert of its own spelling still works.
    store.upsert_device(&device("SIM-0001")).await.unwrap();
    assert_eq!(store.devices().await.unwrap().len(), 1);
}

#[tokio::test]
async fn overview_work_does_not_grow_with_the_devices() {
    let server = Server::start(many_devices(40).await).await;
    let (status, page) = server.get("/").await;
    assert_eq!(status, 200);
    // The 20 most recent runs, newest first, and the counts: not one section per device.
    assert_eq!(page.matches("<tr><td><a href=\"/runs/").count(), 20);
    assert!(page.contains("/devices/SIM-0001") && !page.contains("/devices/D-000"));
    assert!(
        page.contains("41 device(s) · 41 run(s) · 0 running now"),
        "{page}"
    );
    assert!(page.contains("name=\"q\""));
}

#[tokio::test]
async fn dot_segments_and_flags_are_not_serials() {
    let (store, _) = seeded_store("ada", "x").await;
    let server = Server::start(store).await;
    // Raw requests: an HTTP client library would resolve the dot segments itself.
    for path in [
        "/api/devices/%2e%2e/coefficients",
        "/api/devices/%2E/runs",
        "/api/devices/.hidden/coefficients",
        "/api/devices/-rf/coefficients",
        "/devices/%2e%2e",
    ] {
        let request =
            format!("GET {path} HTTP/1.1\r\nhost: localhost\r\nconnection: close\r\n\r\n");
        let answer = raw(&server.base, &request).await;
        assert!(answer.starts_with("HTTP/1.1 400"), "{path}: {answer}");
        assert!(
            answer.contains("invalid serial in the URL"),
            "{path}: {answer}"
        );
    }
    // `calibrate` refuses what the server could not serve, before touching the database.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("s.db");
    for serial in ["..", ".", ".x", "-x"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_strapcal"))
            .args([
                "calibrate",
                "--mock",
                "--quiet",
                &format!("--serial={serial}"),
                "--db",
            ])
            .arg(&db)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{serial}: {stderr}");
        assert!(stderr.contains("serial"), "{serial}: {stderr}");
    }
    assert!(!db.exists(), "a refused serial created the database");
}

#[tokio::test]
async fn run_ids_have_one_spelling() {
    let (store, passed) = seeded_store("ada", "x").await;
    assert_eq!(passed, 1);
    let server = Server::start(store).await;
    assert_eq!(server.get_json("/api/runs/1").await.0, 200);
    for id in ["+1", "01", "1.0", "%2B1", "0x1", "9223372036854775808"] {
        let (status, json) = server.get_json(&format!("/api/runs/{id}")).await;
        assert_eq!(status, 400, "{id}: {json}");
        assert!(json["error"].as_str().unwrap().contains("run id"), "{json}");
    }
    assert_eq!(server.get("/runs/01/allan/ax.svg").await.0, 400);
}

#[tokio::test]
async fn wrong_method_is_405_with_the_json_error() {
    let server = Server::start(Store::open_in_memory().await.unwrap()).await;
    for path in ["/api/devices", "/", "/api/runs/1"] {
        let response = server
            .client
            .delete(format!("{}{path}", server.base))
            .send()
            .await
            .unwrap();
        assert_eq!(response.status().as_u16(), 405, "{path}");
        let body: Value = response.json().await.unwrap();
        assert!(
            body["error"]
                .as_str()
                .unwrap()
                .contains("DELETE is not allowed"),
            "{body}"
        );
    }
}

/// Sends `request` (raw HTTP/1.1) to `base`'s address and returns the whole answer.
async fn raw(base: &str, request: &str) -> String {
    let address = base.trim_start_matches("http://");
    let mut stream = TcpStream::connect(address).await.unwrap();
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut answer = Vec::new();
    stream.read_to_end(&mut answer).await.unwrap();
    String::from_utf8_lossy(&answer).into_owned()
}

#[tokio::test]
async fn only_allowed_hosts_and_origins_are_served() {
    let (store, _) = seeded_store("ada", "x").await;
    let server = Server::start(store).await;
    let get = |host: &str, origin: Option<&str>| {
        let mut request =
            format!("GET /api/devices HTTP/1.1\r\nhost: {host}\r\nconnection: close\r\n");
        if let Some(origin) = origin {
            request.push_str(&format!("origin: {origin}\r\n"));
        }
        request.push_str("\r\n");
        request
    };
    // A DNS-rebinding page reaches the station under its own name.
    let answer = raw(&server.base, &get("evil.example:8080", None)).await;
    assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
    assert!(answer.contains("not served here"), "{answer}");
    let answer = raw(
        &server.base,
        &get("localhost:8080", Some("http://evil.example")),
    )
    .await;
    assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
    assert!(answer.contains("origin"), "{answer}");
    for (host, origin) in [
        ("localhost:1", None),
        ("127.0.0.1", Some("http://127.0.0.1:8080")),
        ("[::1]:80", None),
        ("LOCALHOST", None),
    ] {
        let answer = raw(&server.base, &get(host, origin)).await;
        assert!(answer.starts_with("HTTP/1.1 200"), "{host}: {answer}");
    }
    let answer = raw(&server.base, "GET /api/devices HTTP/1.0\r\n\r\n").await;
    assert!(
        answer.starts_with("HTTP/1.0 400") || answer.starts_with("HTTP/1.1 400"),
        "{answer}"
    );
    // A configured name is served, and then the loopback names only if listed.
    let config = HttpConfig {
        allowed_hosts: vec!["station-7.factory.lan".into()],
        ..HttpConfig::default()
    };
    let store = Store::open_in_memory().await.unwrap();
    let server = Server::start_with(AppState::with_config(store, config)).await;
    let answer = raw(&server.base, &get("Station-7.factory.lan:8080", None)).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    let answer = raw(&server.base, &get("localhost", None)).await;
    assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
}

#[tokio::test]
async fn every_answer_carries_the_security_headers() {
    let server = Server::start(Store::open_in_memory().await.unwrap()).await;
    for path in ["/", "/api/devices", "/no/such", "/static/style.css"] {
        let response = server
            .client
            .get(format!("{}{path}", server.base))
            .send()
            .await
            .unwrap();
        let h = response.headers();
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(csp.contains("default-src 'none'") && csp.contains("frame-ancestors 'none'"));
        // Scripts from this origin only (the panel's file), never inline.
        assert!(
            csp.contains("script-src 'self'") && !csp.contains("unsafe-inline"),
            "{csp}"
        );
        assert_eq!(h["x-content-type-options"], "nosniff", "{path}");
        // Not `no-referrer`: with it, Chromium sends `Origin: null` on the station's own
        // form posts (the login), which the Origin check must refuse.
        assert_eq!(h["referrer-policy"], "same-origin", "{path}");
        assert_eq!(h["x-frame-options"], "DENY", "{path}");
    }
}

#[tokio::test]
async fn reads_carry_an_etag_and_revalidate_to_304() {
    let (store, _) = seeded_store("ada", "x").await;
    let server = Server::start(store.clone()).await;
    let url = format!("{}/api/devices/SB-001/coefficients", server.base);
    let response = server.client.get(&url).send().await.unwrap();
    assert_eq!(response.headers()["cache-control"], "no-cache");
    let etag = response.headers()["etag"].to_str().unwrap().to_owned();
    assert!(etag.starts_with("W/\""), "{etag}");
    let again = server
        .client
        .get(&url)
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status().as_u16(), 304);
    assert_eq!(again.headers()["etag"].to_str().unwrap(), etag);
    assert!(again.bytes().await.unwrap().is_empty());
    // A new passed run changes the answer, so the old tag no longer matches.
    let run = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    let set = coefficient_set(2e-4, 1.00002);
    store
        .finish_run(run, RunOutcome::Passed(set))
        .await
        .unwrap();
    let changed = server
        .client
        .get(&url)
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(changed.status().as_u16(), 200);
    assert_ne!(changed.headers()["etag"].to_str().unwrap(), etag);
}

#[tokio::test]
async fn answers_are_compressed_when_asked() {
    let server = Server::start(many_devices(30).await).await;
    for (encoding, magic) in [("gzip", &[0x1f_u8, 0x8b][..]), ("br", &[][..])] {
        let response = server
            .client
            .get(format!("{}/api/devices", server.base))
            .header("accept-encoding", encoding)
            .send()
            .await
            .unwrap();
        assert_eq!(response.status().as_u16(), 200);
        assert_eq!(response.headers()["content-encoding"], encoding);
        let body = response.bytes().await.unwrap();
        assert!(body.starts_with(magic));
        assert!(
            serde_json::from_slice::<Value>(&body).is_err(),
            "{encoding}: not compressed"
        );
    }
}

/// An operator token of `store`.
async fn operator_token(store: &Store) -> String {
    let secret = auth::new_token_secret().unwrap();
    let id = store
        .create_token(
            Role::Operator,
            "t",
            &auth::sha256(secret.as_bytes()),
            "cli:test",
        )
        .await
        .unwrap();
    auth::format_token(id, &secret)
}

/// A connection to `base` holding one request in flight: a note post whose body never ends.
async fn stalled_request(base: &str, token: &str) -> TcpStream {
    let mut stream = TcpStream::connect(base.trim_start_matches("http://"))
        .await
        .unwrap();
    let head = format!(
        "POST /api/devices/SIM-0001/notes HTTP/1.1\r\nhost: localhost\r\n\
         authorization: Bearer {token}\r\ncontent-type: application/json\r\n\
         content-length: 40\r\n\r\n{{\"text\":"
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    stream
}

/// GETs `path` until it answers `status` (at most 10 s) and returns the last answer.
async fn until_status(server: &Server, path: &str, status: u16) -> (u16, Value, Option<String>) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let response = server
            .client
            .get(format!("{}{path}", server.base))
            .send()
            .await
            .unwrap();
        let got = response.status().as_u16();
        let retry = response
            .headers()
            .get("retry-after")
            .map(|v| v.to_str().unwrap().to_owned());
        let body: Value = response.json().await.unwrap();
        if got == status || Instant::now() > deadline {
            return (got, body, retry);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test]
async fn overload_is_503_with_retry_after_never_500() {
    let config = HttpConfig {
        max_in_flight: 2,
        ..HttpConfig::default()
    };
    let store = many_devices(3).await;
    let token = operator_token(&store).await;
    let server = Server::start_with(AppState::with_config(store, config)).await;
    // Two requests in flight fill the station; the third is shed at once.
    let stalled = [
        stalled_request(&server.base, &token).await,
        stalled_request(&server.base, &token).await,
    ];
    let (status, body, retry) = until_status(&server, "/api/devices", 503).await;
    assert_eq!(status, 503, "{body}");
    assert_eq!(retry.as_deref(), Some("1"));
    assert!(body["error"].as_str().unwrap().contains("busy"), "{body}");
    // When they go, the station answers again.
    drop(stalled);
    let (status, body, _) = until_status(&server, "/api/devices", 200).await;
    assert_eq!(status, 200, "{body}");
}

#[tokio::test]
async fn a_request_past_its_time_is_503() {
    // A request whose body never comes: the handler waits for it until the request timeout.
    let config = HttpConfig {
        request_timeout_ms: 300,
        ..HttpConfig::default()
    };
    let store = many_devices(1).await;
    let token = operator_token(&store).await;
    let server = Server::start_with(AppState::with_config(store, config)).await;
    let mut stream = stalled_request(&server.base, &token).await;
    let mut answer = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(20), stream.read(&mut answer))
        .await
        .expect("answered before the client gave up")
        .unwrap();
    let answer = String::from_utf8_lossy(&answer[..n]).into_owned();
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(answer.contains("retry-after: 1"), "{answer}");
    assert!(answer.contains("took too long"), "{answer}");
}

/// Reads until the server closes `stream`; returns what it sent and how long it took.
async fn until_closed(stream: &mut TcpStream, limit: Duration) -> (String, Duration) {
    let start = Instant::now();
    let mut answer = Vec::new();
    let mut buffer = [0u8; 1024];
    loop {
        match tokio::time::timeout_at((start + limit).into(), stream.read(&mut buffer)).await {
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(n)) => answer.extend_from_slice(&buffer[..n]),
            Err(_) => panic!("the server kept the connection open for {limit:?}"),
        }
    }
    (
        String::from_utf8_lossy(&answer).into_owned(),
        start.elapsed(),
    )
}

#[tokio::test]
async fn idle_and_slow_connections_are_closed() {
    let config = HttpConfig {
        header_read_timeout_ms: 300,
        ..HttpConfig::default()
    };
    let state = AppState::with_config(Store::open_in_memory().await.unwrap(), config);
    let server = Server::start_with(state).await;
    let address = server.base.trim_start_matches("http://").to_owned();
    // A client that connects and sends nothing.
    let mut idle = TcpStream::connect(&address).await.unwrap();
    let (_, took) = until_closed(&mut idle, Duration::from_secs(20)).await;
    assert!(took >= Duration::from_millis(250), "closed after {took:?}");
    // A slow client: one header byte every 50 ms never completes its headers in time.
    let mut slow = TcpStream::connect(&address).await.unwrap();
    let request =
        b"GET /api/devices HTTP/1.1\r\nhost: localhost\r\nx-padding: aaaaaaaaaaaaaaaaaa\r\n\r\n";
    let start = Instant::now();
    let mut closed = false;
    for byte in request {
        if slow.write_all(&[*byte]).await.is_err() {
            closed = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        if start.elapsed() > Duration::from_secs(20) {
            break;
        }
    }
    if !closed {
        let (answer, _) = until_closed(&mut slow, Duration::from_secs(20)).await;
        assert!(
            !answer.contains("200 OK"),
            "a slow client was served: {answer}"
        );
    }
    // A keep-alive connection idle after its request is closed too.
    let mut kept = TcpStream::connect(&address).await.unwrap();
    kept.write_all(b"GET /api/devices HTTP/1.1\r\nhost: localhost\r\n\r\n")
        .await
        .unwrap();
    let (answer, _) = until_closed(&mut kept, Duration::from_secs(20)).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
}

#[tokio::test]
async fn connections_beyond_the_cap_are_refused_with_503() {
    let config = HttpConfig {
        max_connections: 3,
        ..HttpConfig::default()
    };
    let state = AppState::with_config(Store::open_in_memory().await.unwrap(), config);
    let server = Server::start_with(state).await;
    let address = server.base.trim_start_matches("http://").to_owned();
    let mut held = Vec::new();
    for _ in 0..3 {
        held.push(TcpStream::connect(&address).await.unwrap());
    }
    // Give the accept loop the three before the fourth.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut extra = TcpStream::connect(&address).await.unwrap();
    let (answer, _) = until_closed(&mut extra, Duration::from_secs(10)).await;
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(answer.contains("retry-after: 1") && answer.contains("too many open connections"));
    // Once the held ones go, the server answers again.
    drop(held);
    let (status, body, _) = until_status(&server, "/api/devices", 200).await;
    assert_eq!(status, 200, "{body}");
}
