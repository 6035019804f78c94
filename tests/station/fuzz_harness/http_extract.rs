//! Fuzz body of the HTTP extractors (`src/http/extract.rs`) and routing: arbitrary request
//! lines through the station's router, in process (`tower::ServiceExt::oneshot`), over an
//! in-memory store holding one device with one run.
//!
//! Shared by `fuzz/fuzz_targets/http_extract.rs` and `tests/station/fuzz_replay.rs`.
//! Input: `METHOD SP TARGET` (the request line without the version). Invariants: no
//! request is a server error; every 4xx answer is JSON `{"error": "…"}`; a 400 names the
//! bad part of the URL.

use std::sync::OnceLock;

use axum::body::Body;
use axum::http::{Method, Request, StatusCode};
use strapcal::http::{AppState, router};
use strapcal::storage::{
    ChannelCoefficientRecord, DeviceInfo, NewCoefficientSet, NewRun, ReferenceRecord, RunOutcome,
    Store,
};
use strapcal_drivers::SerialNumber;
use tokio::runtime::Runtime;
use tower::ServiceExt;

struct Fixture {
    runtime: Runtime,
    state: AppState,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        let store = runtime.block_on(populated()).expect("in-memory store");
        Fixture {
            runtime,
            state: AppState::new(store),
        }
    })
}

/// An in-memory store with device `SB-FUZZ-01` and one passed run (id 1) with its set.
async fn populated() -> Result<Store, strapcal::storage::StorageError> {
    let store = Store::open_in_memory().await?;
    let serial = SerialNumber::parse("SB-FUZZ-01").expect("serial");
    store
        .upsert_device(&DeviceInfo {
            serial: serial.clone(),
            firmware_version: "sim-1.0.0".into(),
            channel_names: vec!["ax".into()],
            adc_bits: 24,
            adc_full_scale_v: 10.24,
        })
        .await?;
    let run_id = store
        .begin_run(&NewRun {
            serial,
            procedure: "channels".into(),
            started_at: chrono::Utc::now(),
            station_id: "fuzz".into(),
            operator: "fuzz".into(),
            config_toml: String::new(),
            reference: ReferenceRecord {
                instrument: "fuzz".into(),
                certificate: "fuzz".into(),
                value_v: 10.0,
                u_v: 2e-5,
            },
            software_version: "0".into(),
            board: "mock".into(),
        })
        .await?;
    let set = NewCoefficientSet {
        kind: "channel".into(),
        channels: vec![ChannelCoefficientRecord {
            index: 0,
            name: "ax".into(),
            offset_v: 1e-4,
            offset_u_v: 1e-6,
            gain: 1.0001,
            gain_u: 1e-6,
        }],
    };
    store.finish_run(run_id, RunOutcome::Passed(set)).await?;
    Ok(store)
}

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Some(space) = data.iter().position(|&b| b == b' ') else {
        return;
    };
    let (method, target) = (&data[..space], &data[space + 1..]);
    let Ok(method) = Method::from_bytes(method) else {
        return;
    };
    // What hyper would refuse before routing is not the router's business.
    let Ok(request) = Request::builder()
        .method(method)
        .uri(target)
        .header("host", "localhost")
        .body(Body::empty())
    else {
        return;
    };
    let fixture = fixture();
    fixture.runtime.block_on(async {
        let response = router(fixture.state.clone())
            .oneshot(request)
            .await
            .expect("the router is infallible");
        let status = response.status();
        let body = axum::body::to_bytes(response.into_body(), 1 << 24)
            .await
            .expect("body");
        assert!(
            !status.is_server_error(),
            "{status} for {:?}",
            String::from_utf8_lossy(data)
        );
        // Every client error, 405 included, is the API's JSON error.
        if status.is_client_error() {
            let json: serde_json::Value = serde_json::from_slice(&body)
                .unwrap_or_else(|e| panic!("{status} body is not JSON ({e}): {body:?}"));
            let error = json["error"].as_str().expect("an error text");
            if status == StatusCode::BAD_REQUEST {
                assert!(
                    error.contains("in the URL"),
                    "400 without its reason: {error}"
                );
            }
        }
    });
}
