//! The run page (`GET /runs/{id}`) and its downloads over a real loopback server: a `full`
//! run of the simulated block (measurements, verdicts, events, configuration, reference,
//! residual plots, segments and samples CSV parsed with the `csv` crate), and the answers
//! to malformed and unknown run ids and to runs without recorded samples.

use strapcal::config::{Config, StationConfig};
use strapcal::selector::{MockTransport, RigChoice};
use strapcal::sensor_csv::export::SUMMARY_HEADER;
use strapcal::station::boards::open_mock_with_rig;
use strapcal::station::{NoProgress, Procedure, RunContext, calibrate, calibrate_with_rig};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::mock::{BlockSpec, Pacing};
use strapcal_drivers::rig::Rig;

use crate::http::{Server, seeded_store};
use crate::support::{block, file_store, open, quick_config};

/// The quick configuration with 1 s dwells (as the sensor tests use).
pub(crate) fn sensor_config() -> Config {
    let mut station: StationConfig = quick_config().station;
    station.sensors.dwell_s = 1.0;
    Config::from_station(station).expect("valid configuration")
}

/// Runs `procedure` on `spec` (direct transport; the simulated rig for the sensor
/// procedures) into `store`; returns the run id, after checking that it passed.
pub(crate) async fn sim_run(
    spec: &BlockSpec,
    procedure: Procedure,
    config: &Config,
    store: &Store,
) -> i64 {
    let run = RunContext {
        procedure,
        ..RunContext::default()
    };
    let report = if procedure == Procedure::Channels {
        let mut opened = open(spec.clone(), MockTransport::Direct, config).await;
        calibrate(opened.board.as_mut(), config, store, &run, &NoProgress)
            .await
            .unwrap()
    } else {
        let mut opened = open_mock_with_rig(
            spec.clone(),
            MockTransport::Direct,
            config,
            Pacing::Simulated,
            &RigChoice::Sim,
        )
        .await
        .unwrap();
        calibrate_with_rig(
            opened.board.as_mut(),
            opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
            config,
            store,
            &run,
            &NoProgress,
        )
        .await
        .unwrap()
    };
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    report.run_id.expect("a stored run")
}

/// Text as minijinja's HTML autoescape writes it.
pub(crate) fn escaped(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#x27;"),
            '/' => out.push_str("&#x2f;"),
            c => out.push(c),
        }
    }
    out
}

fn csv_reader(body: &str) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_reader(body.as_bytes())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_run_page_shows_a_full_run_and_its_downloads_parse() {
    let (_dir, store) = file_store().await;
    let spec = block(4101);
    let run_id = sim_run(&spec, Procedure::Full, &sensor_config(), &store).await;
    let detail = store.run_detail(run_id).await.unwrap().unwrap();
    let segments = store.sensor_segments(run_id).await.unwrap();
    assert!(!segments.is_empty(), "a full run records its segments");
    let server = Server::start(store.clone()).await;

    let (status, page) = server.get(&format!("/runs/{run_id}")).await;
    assert_eq!(status, 200, "{page}");
    let serial = detail.run.serial.to_string();
    assert!(page.contains(&format!(
        "Run #{run_id} of <a href=\"/devices/{serial}\">{serial}</a>"
    )));
    assert!(!page.contains("{% block"), "no template text left");
    // Times in UTC with the zone written out, and machine-readable for the browser.
    assert!(page.contains(&format!("<time datetime=\"{}\">", detail.run.started_at)));
    assert!(page.contains(&format!(
        "<time datetime=\"{}\">",
        detail.run.ended_at.clone().unwrap()
    )));
    assert!(page.contains(" UTC</time>"));
    // Every measurement with its verdict.
    assert!(!detail.measurements.is_empty());
    for m in &detail.measurements {
        assert!(
            page.contains(&format!("<td>{}</td>", escaped(&m.name))),
            "lacks {}",
            m.name
        );
    }
    for verdict in ["pass", "marginal", "fail"] {
        let expected = detail
            .measurements
            .iter()
            .filter(|m| m.verdict.as_deref() == Some(verdict))
            .count();
        assert_eq!(
            page.matches(&format!("class=\"verdict verdict-{verdict}\""))
                .count(),
            expected,
            "{verdict} verdicts"
        );
    }
    // Every event, the configuration, the reference.
    assert!(!detail.events.is_empty());
    for e in &detail.events {
        assert!(
            page.contains(&escaped(&e.event.message)),
            "lacks event {:?}",
            e.event.message
        );
    }
    assert_eq!(
        page.matches("<tr><td><time datetime=").count(),
        detail.events.len(),
        "one row per event"
    );
    assert!(page.contains(&format!(
        "<pre class=\"config\">{}</pre>",
        escaped(&detail.config_toml)
    )));
    assert!(page.contains(&escaped(&detail.run.reference_instrument)));
    assert!(page.contains(&escaped(&detail.run.reference_certificate)));
    // The coefficients it produced and the residual plots.
    assert!(page.contains("Channel coefficients — run"));
    assert!(page.contains("Accelerometer set"));
    assert!(page.contains("Gyro set"));
    assert!(page.contains(&format!("/runs/{run_id}/residuals/accelerometer.svg")));
    assert!(page.contains(&format!("/runs/{run_id}/residuals/gyro.svg")));
    assert!(page.contains(&format!("href=\"/api/runs/{run_id}\"")));

    let response = server
        .client
        .get(server.url(&format!("/runs/{run_id}/residuals/accelerometer.svg")))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    assert!(
        response.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("image/svg+xml")
    );
    let svg = response.text().await.unwrap();
    let verify = detail
        .accelerometer
        .as_ref()
        .unwrap()
        .estimate
        .residuals
        .iter()
        .filter(|r| r.use_ == "verify")
        .count();
    assert!(verify > 0);
    assert_eq!(svg.matches("class=\"point\"").count(), 3 * verify, "{svg}");
    assert_eq!(svg.matches("class=\"u-bar\"").count(), 3 * verify);

    // samples.csv: the sensor CSV, every sample, bit for bit what the store holds.
    let response = server
        .client
        .get(server.url(&format!("/runs/{run_id}/samples.csv")))
        .send()
        .await
        .unwrap();
    let status = response.status();
    assert_eq!(
        status,
        200,
        "{:?}",
        if status == 200 {
            String::new()
        } else {
            response.text().await.unwrap()
        }
    );
    assert!(
        response.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    assert!(
        response.headers()["content-disposition"]
            .to_str()
            .unwrap()
            .contains(&format!("run-{run_id}-samples.csv"))
    );
    let body = response.text().await.unwrap();
    let mut reader = csv_reader(&body);
    let header: Vec<String> = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_owned)
        .collect();
    // The 17 sensor columns, then the temperatures recorded with every sample.
    let mut want: Vec<String> = strapcal::sensor_csv::column_names()
        .into_iter()
        .map(str::to_owned)
        .collect();
    want.extend(strapcal::sensor_csv::temperature_columns("t1", "t2"));
    assert_eq!(header, want);
    assert!(
        segments
            .iter()
            .all(|s| s.temperature_v.len() == s.samples.len())
    );
    let rows = reader
        .records()
        .collect::<Result<Vec<csv::StringRecord>, _>>()
        .expect("every row parses")
        .len();
    let total: usize = segments.iter().map(|s| s.samples.len()).sum();
    assert_eq!(rows, total, "one row per sample");
    let parsed = strapcal::sensor_csv::parse(body.as_bytes()).unwrap();
    assert_eq!(
        parsed.segments, segments,
        "the samples and temperatures read back bit for bit"
    );
    assert_eq!(parsed.metadata.run_id, Some(run_id));
    assert_eq!(parsed.metadata.serial.as_deref(), Some(serial.as_str()));

    // segments.csv: one row per segment, its sample count and means.
    let (status, body) = server.get(&format!("/runs/{run_id}/segments.csv")).await;
    assert_eq!(status, 200);
    let mut reader = csv_reader(&body);
    let header: Vec<String> = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_owned)
        .collect();
    assert_eq!(header, SUMMARY_HEADER.split(',').collect::<Vec<_>>());
    let records: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(records.len(), segments.len());
    for (record, segment) in records.iter().zip(&segments) {
        assert_eq!(record[0].parse::<u32>().unwrap(), segment.spec.id);
        assert_eq!(&record[1], segment.spec.use_.as_str());
        assert_eq!(record[11].parse::<usize>().unwrap(), segment.samples.len());
        let mean_fz =
            segment.samples.iter().map(|s| s[2]).sum::<f64>() / segment.samples.len() as f64;
        assert!(
            (record[14].parse::<f64>().unwrap() - mean_fz).abs() <= 1e-12 * mean_fz.abs().max(1.0)
        );
    }
    // The device page and the overview link the run page.
    let (_, device_page) = server.get(&format!("/devices/{serial}")).await;
    assert!(device_page.contains(&format!("<a href=\"/runs/{run_id}\">#{run_id}</a>")));
    let (_, overview) = server.get("/").await;
    assert!(overview.contains(&format!("<a href=\"/runs/{run_id}\">#{run_id}</a>")));
}

#[tokio::test]
async fn run_routes_refuse_malformed_and_unknown_ids_and_runs_without_samples() {
    let (store, passed) = seeded_store("ada", "offset out of limits").await;
    let server = Server::start(store).await;

    // A channel run: measurements, limits, verdict, reference, configuration; no downloads
    // but the JSON.
    let (status, page) = server.get(&format!("/runs/{passed}")).await;
    assert_eq!(status, 200, "{page}");
    assert!(page.contains("<td>offset</td>"));
    assert!(page.contains("class=\"verdict verdict-pass\""));
    assert!(page.contains("Fluke 5730A #123") && page.contains("CERT-2026-001"));
    assert!(page.contains(&escaped("[station]\nid = \"station-1\"\n")));
    assert!(!page.contains("samples.csv"));
    for (path, status, needle) in [
        ("/runs/01".to_owned(), 400, "leading zeros"),
        ("/runs/+1".to_owned(), 400, "without sign"),
        ("/runs/0".to_owned(), 400, "positive integer"),
        ("/runs/x".to_owned(), 400, "invalid run id"),
        ("/runs/999".to_owned(), 404, "no run with id 999"),
        ("/runs/01/samples.csv".to_owned(), 400, "invalid run id"),
        (
            "/runs/999/samples.csv".to_owned(),
            404,
            "no run with id 999",
        ),
        (
            "/runs/999/segments.csv".to_owned(),
            404,
            "no run with id 999",
        ),
        (
            format!("/runs/{passed}/samples.csv"),
            404,
            "no recorded sensor segments",
        ),
        (
            format!("/runs/{passed}/segments.csv"),
            404,
            "no recorded sensor segments",
        ),
        (
            format!("/runs/{passed}/residuals/accelerometer.svg"),
            404,
            "has no accelerometer set",
        ),
        (
            format!("/runs/{passed}/residuals/magnetometer.svg"),
            404,
            "accelerometer.svg or gyro.svg",
        ),
        (
            "/runs/01/residuals/gyro.svg".to_owned(),
            400,
            "invalid run id",
        ),
    ] {
        let (got, json) = server.get_json(&path).await;
        assert_eq!(got, status, "{path}: {json}");
        let error = json["error"]
            .as_str()
            .unwrap_or_else(|| panic!("{path}: {json}"));
        assert!(error.contains(needle), "{path}: {error}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_channel_run_of_the_simulated_block_has_no_sample_downloads() {
    let (_dir, store) = file_store().await;
    let run_id = sim_run(&block(4102), Procedure::Channels, &quick_config(), &store).await;
    let server = Server::start(store).await;
    let (status, page) = server.get(&format!("/runs/{run_id}")).await;
    assert_eq!(status, 200);
    assert!(page.contains("Channel coefficients — run"));
    assert!(!page.contains("segments.csv"));
    let (status, json) = server
        .get_json(&format!("/runs/{run_id}/segments.csv"))
        .await;
    assert_eq!(status, 404);
    assert!(
        json["error"]
            .as_str()
            .unwrap()
            .contains("(channels of T-4102)"),
        "{json}"
    );
}
