//! The device page's calibration history over a real loopback server: a sensor set marked
//! stale (page and API) once the channels are recalibrated and fresh again after a `full`
//! run, the coefficient drift plots (one point with its ±u bar per calibration), two runs
//! compared (z checked against the stored sets), and the 400/404 answers to what the routes
//! cannot answer.

use serde_json::Value;
use strapcal::station::Procedure;
use strapcal::storage::RunOutcome;

use crate::fixtures::{coefficient_set, device, measurement, new_run};
use crate::http::{Server, seeded_store};
use crate::run_page::{sensor_config, sim_run};
use crate::support::{block, file_store};

/// The `data-z` of the compare page's row of `coefficient`.
fn z_of(page: &str, coefficient: &str) -> f64 {
    let row_start = page
        .find(&format!("<tr data-coefficient=\"{coefficient}\""))
        .unwrap_or_else(|| panic!("no row {coefficient}"));
    let row = &page[row_start..];
    let row = &row[..row.find("</tr>").unwrap()];
    let z = row.split("data-z=\"").nth(1).expect("a z");
    z[..z.find('"').unwrap()].parse().unwrap()
}

/// Value and u of parameter `name` in a sensor set's JSON.
fn parameter(set: &Value, name: &str) -> (f64, f64) {
    let p = set["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no parameter {name}"));
    (p["value"].as_f64().unwrap(), p["u"].as_f64().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensor_sets_go_stale_with_a_new_channel_set_and_drift_and_compare_show_it() {
    let (_dir, store) = file_store().await;
    let spec = block(4201);
    let serial = spec.serial.to_string();
    let config = sensor_config();
    let server = Server::start(store.clone()).await;
    let coefficients = format!("/api/devices/{serial}/coefficients");

    let full_1 = sim_run(&spec, Procedure::Full, &config, &store).await;
    let (status, view) = server.get_json(&coefficients).await;
    assert_eq!(status, 200);
    let channel_set_1 = view["accelerometer"]["channel_set_id"].as_i64().unwrap();
    for kind in ["accelerometer", "gyro"] {
        assert_eq!(view[kind]["stale"], false, "{kind} after a full run");
        assert_eq!(
            view[kind]["channel_run_id"], full_1,
            "{kind}: fitted with its run's set"
        );
        assert_eq!(view[kind]["channel_set_id"], channel_set_1);
    }
    let (_, page) = server.get(&format!("/devices/{serial}")).await;
    assert!(!page.contains("stale-badge"), "nothing stale yet");

    // New channel set: the sensor sets were fitted against the old one.
    let channels = sim_run(&spec, Procedure::Channels, &config, &store).await;
    let (_, view) = server.get_json(&coefficients).await;
    assert_eq!(view["run_id"], channels);
    for kind in ["accelerometer", "gyro"] {
        assert_eq!(view[kind]["stale"], true, "{kind} after a channel run");
        assert_eq!(view[kind]["run_id"], full_1);
        assert_eq!(view[kind]["channel_set_id"], channel_set_1);
        assert_eq!(view[kind]["channel_run_id"], full_1);
    }
    let (_, page) = server.get(&format!("/devices/{serial}")).await;
    assert_eq!(
        page.matches("<span class=\"stale-badge\">stale</span>")
            .count(),
        2,
        "{page}"
    );
    assert!(page.contains(&format!(
        "<strong>Stale:</strong> this set was fitted against the channel set of run <a href=\"/runs/{full_1}\">"
    )));
    // The run's own JSON says so too.
    let (_, run_json) = server.get_json(&format!("/api/runs/{full_1}")).await;
    assert_eq!(run_json["accelerometer"]["stale"], true);

    // A full run again: fresh.
    let full_2 = sim_run(&spec, Procedure::Full, &config, &store).await;
    let (_, view) = server.get_json(&coefficients).await;
    for kind in ["accelerometer", "gyro"] {
        assert_eq!(
            view[kind]["stale"], false,
            "{kind} after the second full run"
        );
        assert_eq!(view[kind]["channel_run_id"], full_2);
        assert_ne!(view[kind]["channel_set_id"], channel_set_1);
    }
    let (_, page) = server.get(&format!("/devices/{serial}")).await;
    assert!(!page.contains("stale-badge"));
    // History: three runs in a scrolling wrapper; drift plots and the compare form linked.
    assert!(page.contains("<div class=\"table-scroll\">\n<table class=\"runs\">"));
    let channel = view["channels"][0]["name"].as_str().unwrap().to_owned();
    assert!(page.contains(&format!("/devices/{serial}/drift/offset.{channel}.svg")));
    assert!(page.contains(&format!("/devices/{serial}/drift/accelerometer.b_x.svg")));
    assert!(page.contains(&format!("/devices/{serial}/drift/gyro.M_xy.svg")));
    assert!(page.contains(&format!("action=\"/devices/{serial}/compare\"")));

    // Drift: one point with its bar per calibration that has the coefficient.
    for (id, points) in [
        (format!("offset.{channel}"), 3),
        (format!("gain.{channel}"), 3),
        ("accelerometer.b_x".to_owned(), 2),
        ("gyro.M_zz".to_owned(), 2),
    ] {
        let path = format!("/devices/{serial}/drift/{id}.svg");
        let response = server.client.get(server.url(&path)).send().await.unwrap();
        assert_eq!(response.status(), 200, "{path}");
        assert!(
            response.headers()["content-type"]
                .to_str()
                .unwrap()
                .starts_with("image/svg+xml")
        );
        let svg = response.text().await.unwrap();
        assert_eq!(
            svg.matches("class=\"point\"").count(),
            points,
            "{path}: {svg}"
        );
        assert_eq!(svg.matches("class=\"u-bar\"").count(), points, "{path}");
        assert!(
            svg.contains(&format!(">#{full_1}</text>"))
                && svg.contains(&format!(">#{full_2}</text>"))
        );
    }

    // Compare the two full runs: z from the stored sets.
    let (status, page) = server
        .get(&format!("/devices/{serial}/compare?a={full_1}&b={full_2}"))
        .await;
    assert_eq!(status, 200, "{page}");
    let (_, a) = server.get_json(&format!("/api/runs/{full_1}")).await;
    let (_, b) = server.get_json(&format!("/api/runs/{full_2}")).await;
    for name in ["b_x", "S_yz", "S_zz"] {
        let (va, ua) = parameter(&a["accelerometer"], name);
        let (vb, ub) = parameter(&b["accelerometer"], name);
        let expected = (vb - va) / (ua * ua + ub * ub).sqrt();
        let z = z_of(&page, &format!("accelerometer.{name}"));
        assert!(
            (z - expected).abs() <= 1e-9 * expected.abs().max(1.0),
            "{name}: {z} vs {expected}"
        );
    }
    let ca = &a["coefficients"]["channels"][0];
    let cb = &b["coefficients"]["channels"][0];
    let expected = (cb["gain"].as_f64().unwrap() - ca["gain"].as_f64().unwrap())
        / ca["gain_u"]
            .as_f64()
            .unwrap()
            .hypot(cb["gain_u"].as_f64().unwrap());
    let z = z_of(&page, &format!("gain.{channel}"));
    assert!(
        (z - expected).abs() <= 1e-9 * expected.abs().max(1.0),
        "gain: {z} vs {expected}"
    );
    // A channel run against a full run: the sensor coefficients are in one run only.
    let (status, page) = server
        .get(&format!(
            "/devices/{serial}/compare?a={channels}&b={full_2}"
        ))
        .await;
    assert_eq!(status, 200);
    assert!(page.contains("<tr data-coefficient=\"gyro.b_x\""));
    z_of(&page, &format!("offset.{channel}"));
}

#[tokio::test]
async fn compare_is_exact_and_refuses_what_it_cannot_compare() {
    let (store, passed) = seeded_store("ada", "offset out of limits").await;
    // A second channel run of SB-001 with known coefficients, and a run of SB-002.
    let second = store.begin_run(&new_run("SB-001", "ada")).await.unwrap();
    store
        .add_measurements(second, &[measurement("offset", "pass")])
        .await
        .unwrap();
    store
        .finish_run(second, RunOutcome::Passed(coefficient_set(2e-4, 1.00002)))
        .await
        .unwrap();
    store.upsert_device(&device("SB-003")).await.unwrap();
    let other = store.begin_run(&new_run("SB-003", "ada")).await.unwrap();
    store
        .finish_run(other, RunOutcome::Passed(coefficient_set(1e-4, 1.0)))
        .await
        .unwrap();
    let history = store
        .history(&crate::fixtures::serial("SB-001"))
        .await
        .unwrap();
    let failed = history
        .iter()
        .find(|r| r.coefficient_set_id.is_none())
        .expect("the seeded failed run")
        .id;
    let server = Server::start(store.clone()).await;

    let (a, b) = (
        store.run_detail(passed).await.unwrap().unwrap(),
        store.run_detail(second).await.unwrap().unwrap(),
    );
    let (status, page) = server
        .get(&format!("/devices/SB-001/compare?a={passed}&b={second}"))
        .await;
    assert_eq!(status, 200, "{page}");
    let (ca, cb) = (
        &a.coefficients.as_ref().unwrap().channels[1],
        &b.coefficients.as_ref().unwrap().channels[1],
    );
    let expected = (cb.offset_v - ca.offset_v) / ca.offset_u_v.hypot(cb.offset_u_v);
    assert!(
        (z_of(&page, "offset.ay") - expected).abs() < 1e-9,
        "{expected}"
    );
    let expected = (cb.gain - ca.gain) / ca.gain_u.hypot(cb.gain_u);
    assert!(
        (z_of(&page, "gain.ax") - expected).abs() < 1e-9,
        "{expected}"
    );
    assert!(page.contains("class=\"flagged\""), "|z| > 2 is flagged");
    // A run with itself: z = 0.
    let (_, page) = server
        .get(&format!("/devices/SB-001/compare?a={passed}&b={passed}"))
        .await;
    assert_eq!(z_of(&page, "offset.ax"), 0.0);
    // The device page lists both calibrations in its compare form.
    let (_, page) = server.get("/devices/SB-001").await;
    assert!(page.contains(&format!("<option value=\"{second}\" selected>")));

    let compare = |query: String| format!("/devices/SB-001/compare{query}");
    for (path, status, needle) in [
        (compare(String::new()), 400, "?a= is missing"),
        (compare(format!("?a={passed}")), 400, "?b= is missing"),
        (
            compare(format!("?a=01&b={passed}")),
            400,
            "invalid ?a=\"01\"",
        ),
        (
            compare(format!("?a={passed}&b=-3")),
            400,
            "invalid ?b=\"-3\"",
        ),
        (
            compare(format!("?a=999&b={passed}")),
            404,
            "no run with id 999 (?a=)",
        ),
        (
            compare(format!("?a={passed}&b={other}")),
            400,
            "is a run of device SB-003, not of SB-001",
        ),
        (
            compare(format!("?a={passed}&b={failed}")),
            404,
            "produced no coefficients",
        ),
        (
            format!("/devices/NOPE/compare?a={passed}&b={second}"),
            404,
            "no device with serial NOPE",
        ),
        (
            format!("/devices/.x/compare?a={passed}&b={second}"),
            400,
            "invalid serial",
        ),
        (
            "/devices/SB-001/drift/bogus.svg".into(),
            404,
            "no coefficient \"bogus\"",
        ),
        (
            "/devices/SB-001/drift/gyro.Q_x.svg".into(),
            404,
            "no coefficient",
        ),
        (
            "/devices/SB-001/drift/gyro.b_x.svg".into(),
            404,
            "has no calibration with coefficient gyro.b_x",
        ),
        (
            "/devices/SB-002/drift/offset.ax.svg".into(),
            404,
            "has no calibration",
        ),
        (
            "/devices/NOPE/drift/offset.ax.svg".into(),
            404,
            "no device with serial NOPE",
        ),
        (
            "/devices/-rf/drift/offset.ax.svg".into(),
            400,
            "invalid serial",
        ),
    ] {
        let (got, json) = server.get_json(&path).await;
        assert_eq!(got, status, "{path}: {json}");
        let error = json["error"]
            .as_str()
            .unwrap_or_else(|| panic!("{path}: {json}"));
        assert!(error.contains(needle), "{path}: {error}");
    }
    // Drift of the channel runs: two points, oldest first; a serial in another case works.
    let (status, svg) = server.get("/devices/sb-001/drift/offset.ay.svg").await;
    assert_eq!(status, 200);
    assert_eq!(svg.matches("class=\"point\"").count(), 2, "{svg}");
    let first = svg.find(&format!(">#{passed}</text>")).unwrap();
    assert!(first < svg.find(&format!(">#{second}</text>")).unwrap());
    // Channel ay of the first run: 2 × 1.25e-4 V ± 1.5 µV, shown in µV.
    assert!(svg.contains("250.000 ± 1.50 µV"), "{svg}");
}
