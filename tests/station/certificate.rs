//! The calibration certificate over a real socket (issue 12, item 6): a real `full` run of the
//! simulated block gets a certificate whose HTML, JSON and PDF carry the serial, the number
//! and every coefficient with its U; poppler renders and reads the PDF (`pdftoppm`,
//! `pdftotext`: `apt-get install poppler-utils`; the test fails without them); the SHA-256 is
//! recomputed from `GET /api/runs/{id}`; the sign-off refuses anonymous callers, viewers,
//! operators and a missing CSRF token, is audited and happens once; runs that did not pass
//! have no certificate. Page 1 is saved as `target/screenshots/certificate-page1.png`.

use std::path::{Path, PathBuf};
use std::process::Command;

use reqwest::StatusCode;
use reqwest::header::{CONTENT_DISPOSITION, CONTENT_TYPE, COOKIE, SET_COOKIE};
use serde_json::{Value, json};
use strapcal::auth::{self, Role};
use strapcal::storage::{RunOutcome, Store};

use crate::fixtures::{coefficient_set, device, measurement, new_run};
use crate::http::Server;

use crate::auth::PASSWORD;

/// A quick station configuration (as `strapcal dev populate`'s templates use).
const QUICK_CONFIG: &str = "\
[channels]
stages = 3
pilot_cycles = 5
target_offset_u_v = 1e-6
min_cycles = 5
max_cycles = 40

[sensors]
dwell_s = 1.0
";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
}

/// A poppler tool, or a failure that says how to get it.
fn poppler(tool: &str) -> Command {
    let found = Command::new(tool).arg("-v").output().is_ok();
    assert!(
        found,
        "{tool} is missing: the certificate test needs poppler-utils \
         (apt-get install poppler-utils; .ci/run installs it)"
    );
    Command::new(tool)
}

/// `tool args…`, which must succeed.
fn run(mut command: Command) {
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{command:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A station database at `dir` with a real passed `full` run of CERT-0001 (through the
/// binary, on the simulated block and rig); returns its path and the run id.
async fn full_run(dir: &Path) -> (PathBuf, i64) {
    let db = dir.join("station.db");
    let config = dir.join("station.toml");
    std::fs::write(&config, QUICK_CONFIG).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_strapcal"))
        .args(["calibrate", "--mock", "--serial", "CERT-0001", "--quiet"])
        .args(["--procedure", "full", "--config"])
        .arg(&config)
        .arg("--db")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "calibrate --procedure full: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let store = Store::open(&db).await.unwrap();
    let history = store
        .history(&crate::fixtures::serial("CERT-0001"))
        .await
        .unwrap();
    store.close().await;
    (db, history[0].id)
}

/// The canonical JSON of docs/http.md, written independently of the station's: keys sorted,
/// no whitespace, serde_json's numbers and strings.
fn canonical(value: &Value) -> String {
    match value {
        Value::Object(map) => {
            let mut keys: Vec<_> = map.keys().collect();
            keys.sort();
            let body: Vec<String> = keys
                .into_iter()
                .map(|k| format!("{}:{}", Value::String(k.clone()), canonical(&map[k])))
                .collect();
            format!("{{{}}}", body.join(","))
        }
        Value::Array(items) => {
            let body: Vec<String> = items.iter().map(canonical).collect();
            format!("[{}]", body.join(","))
        }
        other => other.to_string(),
    }
}

/// The certificate hash recomputed from `GET /api/runs/{id}` alone.
fn recomputed_hash(detail: &Value) -> String {
    let channels = match &detail["coefficients"] {
        Value::Null => json!([]),
        c => c["channels"].clone(),
    };
    let document = json!({
        "format": "strapcal-certificate-sets/1",
        "run_id": detail["run"]["id"],
        "serial": detail["run"]["serial"],
        "channel_set_id": detail["run"]["coefficient_set_id"],
        "channels": channels,
        "accelerometer": detail["accelerometer"],
        "gyro": detail["gyro"],
    });
    let hash = auth::sha256(canonical(&document).as_bytes());
    hash.iter().map(|b| format!("{b:02x}")).collect()
}

/// Every (quantity, value, U) row of the certificate JSON.
fn result_rows(cert: &Value) -> Vec<(String, String, String)> {
    cert["results"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|t| t["rows"].as_array().unwrap().iter())
        .map(|r| {
            (
                r["quantity"].as_str().unwrap().to_owned(),
                r["value"].as_str().unwrap().to_owned(),
                r["expanded_u"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

/// `text` contains the serial, the number and every row's value and U.
fn assert_carries(what: &str, text: &str, cert: &Value) {
    for needle in [
        cert["device"]["serial"].as_str().unwrap(),
        cert["number"].as_str().unwrap(),
    ] {
        assert!(text.contains(needle), "{what} lacks {needle:?}");
    }
    for (quantity, value, u) in result_rows(cert) {
        assert!(text.contains(&value), "{what} lacks {quantity} = {value}");
        assert!(text.contains(&u), "{what} lacks U({quantity}) = {u}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_run_has_a_certificate_in_html_json_and_pdf_with_a_recomputable_hash() {
    let dir = tempfile::tempdir().unwrap();
    let (db, run_id) = full_run(dir.path()).await;
    let server = Server::start(Store::open(&db).await.unwrap()).await;

    let (status, detail) = server.get_json(&format!("/api/runs/{run_id}")).await;
    assert_eq!(status, 200);
    let (status, cert) = server
        .get_json(&format!("/api/runs/{run_id}/certificate"))
        .await;
    assert_eq!(status, 200, "{cert}");
    assert_eq!(cert["title"], "Calibration certificate");
    assert_eq!(
        cert["sha256"],
        recomputed_hash(&detail),
        "the hash is recomputable"
    );
    assert_eq!(cert["authorization"]["state"], "draft");
    assert_eq!(cert["coverage_k"], 2.0);
    // Every stored coefficient is on it: offset and gain per channel, every sensor parameter.
    let channels = detail["coefficients"]["channels"].as_array().unwrap().len();
    let parameters = |kind: &str| detail[kind]["parameters"].as_array().unwrap().len();
    assert!(channels >= 6);
    let rows = result_rows(&cert);
    assert_eq!(
        rows.len(),
        2 * channels + parameters("accelerometer") + parameters("gyro")
    );
    assert_eq!(
        cert["record"]["channel_set_id"],
        detail["run"]["coefficient_set_id"]
    );
    assert_eq!(cert["record"]["sensor_sets"].as_array().unwrap().len(), 2);
    assert!(
        cert["conditions"][0]["text"]
            .as_str()
            .unwrap()
            .contains("not recorded")
    );

    let (status, html) = server.get(&format!("/runs/{run_id}/certificate")).await;
    assert_eq!(status, 200);
    assert_carries("the HTML", &html, &cert);
    assert!(html.contains("DRAFT — not authorized"), "{html}");
    assert!(html.contains(cert["sha256"].as_str().unwrap()));
    assert!(html.contains("/static/certificate.css"));

    let response = server
        .client
        .get(server.url(&format!("/runs/{run_id}/certificate.pdf")))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.headers()[CONTENT_TYPE], "application/pdf");
    assert_eq!(
        response.headers()[CONTENT_DISPOSITION],
        format!("attachment; filename=\"strapcal-CERT-0001-run{run_id}.pdf\"").as_str()
    );
    let pdf = response.bytes().await.unwrap();
    assert!(pdf.starts_with(b"%PDF-"));
    let screenshots = root().join("target/screenshots");
    std::fs::create_dir_all(&screenshots).unwrap();
    let pdf_path = screenshots.join("certificate.pdf");
    std::fs::write(&pdf_path, &pdf).unwrap();

    let text_path = dir.path().join("certificate.txt");
    let mut to_text = poppler("pdftotext");
    to_text.arg("-layout").arg(&pdf_path).arg(&text_path);
    run(to_text);
    let text = std::fs::read_to_string(&text_path).unwrap();
    assert_carries("the PDF", &text, &cert);
    assert!(text.contains("Calibration certificate"));
    assert!(text.contains("DRAFT"), "{text}");
    let pages = text.matches("page 1 of ").count();
    assert_eq!(pages, 1, "page numbering: {text}");
    let n: usize = text
        .split("page 1 of ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("page 1 of n");
    assert!(
        n >= 2,
        "the results and checks of a full run take more than a page"
    );
    for i in 1..=n {
        assert!(text.contains(&format!("page {i} of {n}")), "page {i}");
    }
    let number = cert["number"].as_str().unwrap();
    assert!(
        text.matches(number).count() >= n,
        "the certificate number is on every page"
    );
    assert!(
        text.contains("±") || text.contains("µV"),
        "WinAnsi signs survive"
    );

    let png_prefix = screenshots.join("certificate-page1");
    let mut to_png = poppler("pdftoppm");
    to_png
        .args(["-png", "-r", "80", "-f", "1", "-l", "1", "-singlefile"])
        .arg(&pdf_path)
        .arg(&png_prefix);
    run(to_png);
    let png = std::fs::read(screenshots.join("certificate-page1.png")).unwrap();
    assert!(
        png.len() > 1000 && png.starts_with(b"\x89PNG"),
        "a rendered page 1"
    );
}

/// A store with a passed channel run, a failed run and a running run of SB-001, and users
/// vera (viewer), otto (operator), erin (engineer); returns the store and the run ids.
async fn seeded() -> (Store, i64, i64, i64) {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device("SB-001")).await.unwrap();
    crate::auth::add_users(&store).await;
    let passed = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    store
        .add_measurements(passed, &[measurement("zero_error", "pass")])
        .await
        .unwrap();
    store
        .finish_run(
            passed,
            RunOutcome::Passed(coefficient_set(1.25e-4, 1.0000123)),
        )
        .await
        .unwrap();
    let failed = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    let outcome = RunOutcome::Failed {
        reason: "outside limits: ax zero_error".into(),
    };
    store.finish_run(failed, outcome).await.unwrap();
    let running = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    (store, passed, failed, running)
}

/// A logged-in session: (cookie header value, CSRF token).
async fn login(server: &Server, name: &str) -> (String, String) {
    let response = client().get(server.url("/login")).send().await.unwrap();
    let login_cookie = response
        .headers()
        .get_all(SET_COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .find_map(|v| v.strip_prefix("strapcal_login_csrf="))
        .map(|v| v.split(';').next().unwrap().to_owned())
        .unwrap();
    let html = response.text().await.unwrap();
    let marker = r#"name="csrf" value=""#;
    let start = html.find(marker).unwrap() + marker.len();
    let field = html[start..].split('"').next().unwrap().to_owned();
    let response = client()
        .post(server.url("/login"))
        .header(COOKIE, format!("strapcal_login_csrf={login_cookie}"))
        .form(&[("name", name), ("password", PASSWORD), ("csrf", &field)])
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::SEE_OTHER, "login of {name}");
    let session = response
        .headers()
        .get_all(SET_COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .find_map(|v| v.strip_prefix("strapcal_session="))
        .map(|v| v.split(';').next().unwrap().to_owned())
        .unwrap();
    let cookie = format!("strapcal_session={session}");
    let me: Value = client()
        .get(server.url("/api/session"))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    (cookie, me["csrf_token"].as_str().unwrap().to_owned())
}

/// `POST /runs/{id}/certificate/signoff` as a form with `csrf` (if any) and `cookie`.
async fn sign_form(server: &Server, run_id: i64, cookie: Option<&str>, csrf: Option<&str>) -> u16 {
    let mut request = client().post(server.url(&format!("/runs/{run_id}/certificate/signoff")));
    if let Some(cookie) = cookie {
        request = request.header(COOKIE, cookie);
    }
    let fields: Vec<(&str, &str)> = csrf.map(|c| ("csrf", c)).into_iter().collect();
    request
        .form(&fields)
        .send()
        .await
        .unwrap()
        .status()
        .as_u16()
}

#[tokio::test]
async fn signoff_takes_an_engineer_with_csrf_is_audited_and_happens_once() {
    let (store, passed, _, _) = seeded().await;
    let server = Server::start(store.clone()).await;
    assert_eq!(
        sign_form(&server, passed, None, None).await,
        401,
        "anonymous"
    );
    for name in ["vera", "otto"] {
        let (cookie, csrf) = login(&server, name).await;
        assert_eq!(
            sign_form(&server, passed, Some(&cookie), Some(&csrf)).await,
            403,
            "{name} is not an engineer"
        );
    }
    let (cookie, csrf) = login(&server, "erin").await;
    // The page offers the form to the engineer.
    let page = client()
        .get(server.url(&format!("/runs/{passed}/certificate")))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(page.contains(&format!("value=\"{csrf}\"")), "{page}");
    assert!(page.contains("DRAFT — not authorized"));
    assert_eq!(
        sign_form(&server, passed, Some(&cookie), None).await,
        403,
        "missing CSRF token"
    );
    assert_eq!(
        sign_form(&server, passed, Some(&cookie), Some("wrong")).await,
        403,
        "wrong CSRF token"
    );
    let stale = client()
        .post(server.url(&format!("/runs/{passed}/certificate/signoff")))
        .header(COOKIE, &cookie)
        .header("x-csrf-token", &csrf)
        .json(&json!({ "sha256": "0".repeat(64) }))
        .send()
        .await
        .unwrap();
    assert_eq!(
        stale.status().as_u16(),
        409,
        "a hash other than the stored sets'"
    );
    assert_eq!(
        sign_form(&server, passed, Some(&cookie), Some(&csrf)).await,
        303
    );

    let (_, cert) = server
        .get_json(&format!("/api/runs/{passed}/certificate"))
        .await;
    assert_eq!(cert["authorization"]["state"], "authorized", "{cert}");
    let text = cert["authorization"]["text"].as_str().unwrap();
    assert!(
        text.starts_with("Authorized by erin (engineer) at "),
        "{text}"
    );
    assert!(text.ends_with(" UTC"), "{text}");
    assert_eq!(cert["authorization"]["signoff"]["sha256"], cert["sha256"]);
    let (_, html) = server.get(&format!("/runs/{passed}/certificate")).await;
    assert!(html.contains(text) && !html.contains("DRAFT"), "{html}");
    assert!(cert["dates"]["issued_at"].is_string());

    assert_eq!(
        sign_form(&server, passed, Some(&cookie), Some(&csrf)).await,
        409,
        "a second sign-off"
    );
    let audit = store.audit(0, 1000).await.unwrap();
    let row = audit
        .iter()
        .find(|e| e.action == "certificate.signoff")
        .expect("an audit row");
    assert_eq!(row.actor, "user:erin");
    assert_eq!(row.target, format!("run:{passed}"));
    assert_eq!(row.detail["sha256"], cert["sha256"]);
    assert_eq!(row.detail["certificate"], cert["number"]);
    assert_eq!(
        audit
            .iter()
            .filter(|e| e.action == "certificate.signoff")
            .count(),
        1
    );
}

#[tokio::test]
async fn an_engineer_token_signs_with_json_and_no_csrf() {
    let (store, passed, failed, _) = seeded().await;
    let (id, token) = crate::auth::token(&store, Role::Engineer).await;
    let server = Server::start(store).await;
    let post = |run_id: i64| {
        client()
            .post(server.url(&format!("/runs/{run_id}/certificate/signoff")))
            .bearer_auth(&token)
            .json(&json!({}))
            .send()
    };
    let response = post(passed).await.unwrap();
    assert_eq!(response.status().as_u16(), 200);
    let signed: Value = response.json().await.unwrap();
    assert_eq!(signed["signed_by"], format!("token:{id}"));
    assert_eq!(post(passed).await.unwrap().status().as_u16(), 409);
    assert_eq!(post(failed).await.unwrap().status().as_u16(), 404);
}

#[tokio::test]
async fn runs_that_did_not_pass_have_no_certificate_and_say_why() {
    let (store, _, failed, running) = seeded().await;
    let server = Server::start(store).await;
    for path in [
        format!("/runs/{failed}/certificate"),
        format!("/runs/{failed}/certificate.pdf"),
        format!("/api/runs/{failed}/certificate"),
    ] {
        let (status, body) = server.get_json(&path).await;
        assert_eq!(status, 404, "{path}");
        let error = body["error"].as_str().unwrap();
        assert!(
            error.contains("failed") && error.contains("passed"),
            "{error}"
        );
    }
    let (status, body) = server
        .get_json(&format!("/api/runs/{running}/certificate"))
        .await;
    assert_eq!(status, 409, "{body}");
    assert!(body["error"].as_str().unwrap().contains("running"));
    let (status, _) = server.get_json("/api/runs/999/certificate").await;
    assert_eq!(status, 404);
    for id in ["01", "+1", "0", "-1"] {
        let (status, _) = server
            .get_json(&format!("/runs/{id}/certificate.pdf"))
            .await;
        assert_eq!(status, 400, "run id {id:?}");
    }
}
