//! The device page's "Thermal model" section (issue 13, point 6) over a real socket: after a
//! `thermal` run on the simulated block the page has one plot per parameter of each model,
//! each served as SVG by `GET /devices/{serial}/thermal/{group}/{index}.svg`; a device
//! without a thermal set has no such section; bad URLs are named 400s and 404s.

use strapcal::storage::{RunOutcome, Store};
use strapcal_drivers::chamber::ChamberFaults;

use crate::fixtures::{coefficient_set, device, new_run};
use crate::http::Server;
use crate::thermal::{run_thermal, thermal_block, thermal_config};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_device_page_plots_every_thermal_parameter_against_temperature() {
    let store = Store::open_in_memory().await.unwrap();
    let spec = thermal_block(65_000);
    let serial = spec.serial.to_string();
    let out = run_thermal(spec, &thermal_config(), &store, ChamberFaults::default()).await;
    let set = out.set.expect("a thermal set");
    // A second device with a channel set only.
    store.upsert_device(&device("SB-077")).await.unwrap();
    let run = store.begin_run(&new_run("SB-077", "ada")).await.unwrap();
    store
        .finish_run(run, RunOutcome::Passed(coefficient_set(1.25e-4, 1.0000123)))
        .await
        .unwrap();
    let server = Server::start(store).await;

    let (status, page) = server.get(&format!("/devices/{serial}")).await;
    assert_eq!(status, 200, "{page}");
    assert!(page.contains("<h2>Thermal model</h2>"), "{page}");
    let groups = [
        ("accelerometer", &set.accelerometer),
        ("gyro", &set.gyro),
        ("channels", &set.channels),
    ];
    let total: usize = groups.iter().map(|(_, g)| g.model.parameters.len()).sum();
    assert_eq!(
        page.matches(&format!("src=\"/devices/{serial}/thermal/"))
            .count(),
        total,
        "one plot per parameter"
    );
    for (id, g) in groups {
        assert!(page.contains(&format!("id=\"thermal-{id}\"")), "{id}");
        for (k, p) in g.model.parameters.iter().enumerate() {
            let path = format!("/devices/{serial}/thermal/{id}/{k}.svg");
            assert!(page.contains(&format!("src=\"{path}\"")), "{path}");
            assert!(
                page.contains(&format!("<figcaption>{} · ", p.name)),
                "{path}"
            );
            let (status, svg) = server.get(&path).await;
            assert_eq!(status, 200, "{path}: {svg}");
            assert!(svg.starts_with("<svg "), "{path}: {svg}");
            assert!(!svg.contains("<script"), "{path}");
            // Every setpoint's point (one held out, hollow), the fit and its band.
            assert_eq!(
                svg.matches("<g class=\"point ").count(),
                g.points.len(),
                "{path}: {svg}"
            );
            assert_eq!(svg.matches("held-out").count(), 1, "{path}: {svg}");
            assert!(svg.contains("<polyline class=\"fit\""), "{path}: {svg}");
            assert!(svg.contains("<polygon class=\"band\""), "{path}: {svg}");
            assert!(svg.contains("temperature [°C]"), "{path}");
            assert!(!svg.contains("class=\"note\""), "{path}: {svg}");
        }
    }
    let response = server
        .client
        .get(server.url(&format!("/devices/{serial}/thermal/gyro/0.svg")))
        .send()
        .await
        .unwrap();
    assert_eq!(
        response.headers()["content-type"],
        "image/svg+xml; charset=utf-8"
    );

    // Without a thermal set: no section, no plot.
    let (status, page) = server.get("/devices/SB-077").await;
    assert_eq!(status, 200, "{page}");
    assert!(!page.contains("Thermal model"), "{page}");
    assert!(!page.contains("/thermal/"), "{page}");

    let n_accel = set.accelerometer.model.parameters.len();
    for (path, code, needle) in [
        (
            format!("/devices/{serial}/thermal/accelerometer/{n_accel}.svg"),
            404,
            format!("has {n_accel} parameters"),
        ),
        (
            format!("/devices/{serial}/thermal/magnetometer/0.svg"),
            404,
            "no thermal group".to_owned(),
        ),
        (
            format!("/devices/{serial}/thermal/gyro/01.svg"),
            400,
            "invalid parameter index".to_owned(),
        ),
        (
            format!("/devices/{serial}/thermal/gyro/-1.svg"),
            400,
            "invalid parameter index".to_owned(),
        ),
        (
            format!("/devices/{serial}/thermal/gyro/0.png"),
            404,
            "no thermal plot".to_owned(),
        ),
        (
            "/devices/SB-077/thermal/gyro/0.svg".to_owned(),
            404,
            "no thermal set".to_owned(),
        ),
        (
            "/devices/NO-SUCH-1/thermal/gyro/0.svg".to_owned(),
            404,
            "no device".to_owned(),
        ),
        (
            "/devices/..bad/thermal/gyro/0.svg".to_owned(),
            400,
            "invalid serial".to_owned(),
        ),
    ] {
        let (status, body) = server.get(&path).await;
        assert_eq!(status, code, "{path}: {body}");
        assert!(body.contains(&needle), "{path}: {body}");
    }
}
