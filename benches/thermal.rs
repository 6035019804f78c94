//! Thermal benchmark: the whole `thermal` procedure (soak method, the default `[thermal]`
//! plan and `[sensors]` steps) on the simulated block in the simulated chamber, direct
//! transport, against the block time it simulates.
//!
//! Run with `cargo bench --bench thermal`. One run of a seeded block with the default
//! thermal behaviour (τ = 30 min); prints
//! the block time simulated (the chamber air's clock), the wall time and their ratio, and
//! the size of the SQLite file the run was stored in.

use std::time::Instant;

use strapcal::config::Config;
use strapcal::station::boards::mock_site;
use strapcal::station::{Fixtures, NoProgress, Procedure, RunContext, calibrate_with};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::chamber::{Chamber, SimChamber};
use strapcal_drivers::mock::{AirHandle, AirSettings, BlockSpec, SimBoard, SimDevice};
use strapcal_drivers::rig::{Rig, SimRig};

async fn one(label: &str, tau_s: Option<f64>) {
    let config = Config::default();
    let dir = std::env::temp_dir().join(format!("strapcal-bench-thermal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join(format!("{}.db", tau_s.unwrap_or(0.0)));
    let _ = std::fs::remove_file(&db);
    let store = Store::open(&db).await.unwrap();
    let mut spec =
        BlockSpec::random(7, SerialNumber::parse("BENCH-T-7").unwrap()).with_random_thermal(7);
    if let Some(tau) = tau_s {
        spec.thermal.as_mut().unwrap().tau_s = tau;
    }
    let mut device = SimDevice::new(spec.clone());
    let air = AirHandle::new(AirSettings {
        initial_c: spec.environment.temperature_c,
        ..AirSettings::default()
    });
    device.attach_air(&air);
    let rig = SimRig::new(mock_site(&config));
    rig.attach(&mut device);
    let mut rig = rig;
    let mut chamber = SimChamber::new(air.clone()).with_probe(config.station.thermal.probe_u_c, 7);
    let mut board = SimBoard::new(device);
    let start = Instant::now();
    let report = calibrate_with(
        &mut board,
        Fixtures {
            rig: Some(&mut rig as &mut dyn Rig),
            chamber: Some(&mut chamber as &mut dyn Chamber),
        },
        &config,
        &store,
        &RunContext {
            procedure: Procedure::Thermal,
            ..RunContext::default()
        },
        &NoProgress,
    )
    .await
    .unwrap();
    let wall_s = start.elapsed().as_secs_f64();
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    let block_s = air.snapshot().time_s;
    store.close().await;
    let db_mb = std::fs::metadata(&db).map_or(0.0, |m| m.len() as f64 / 1e6);
    println!(
        "{label}: {:.2} h of block time in {wall_s:.1} s of wall time ({:.0}× real time); \
         database {db_mb:.0} MB (recorded segments of 7 setpoints)",
        block_s / 3600.0,
        block_s / wall_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    one("thermal, default block (tau 1800 s), default plan", None).await;
}
