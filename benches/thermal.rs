//! Thermal benchmark: the whole `thermal` procedure (the default `[thermal]` plan and
//! `[sensors]` steps) on the simulated block in the simulated chamber, direct transport,
//! against the block time it simulates — by the soak method and by the ramp method on the
//! same block, so the two methods' chamber time and held-out residuals compare.
//!
//! Run with `cargo bench --bench thermal`. One run per method of a seeded block with the
//! default thermal behaviour (τ = 30 min); prints the block time simulated (the chamber
//! air's clock, = the chamber time), the wall time and their ratio, the size of the SQLite
//! file, and the held-out residuals: the mean χ²/n of their vectors and the RMS of the
//! accelerometer-bias residuals (mg) and gyro-bias residuals (°/h).

use std::time::Instant;

use strapcal::config::{Config, ThermalMethod};
use strapcal::station::boards::mock_site;
use strapcal::station::{Fixtures, NoProgress, Procedure, RunContext, calibrate_with};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::chamber::{Chamber, SimChamber};
use strapcal_drivers::mock::{AirHandle, AirSettings, BlockSpec, SimBoard, SimDevice};
use strapcal_drivers::rig::{Rig, SimRig};

async fn one(label: &str, method: ThermalMethod) {
    let mut station = Config::default().station;
    station.thermal.method = method;
    let config = Config::from_station(station).unwrap();
    let dir = std::env::temp_dir().join(format!("strapcal-bench-thermal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join(format!("{method:?}.db"));
    let _ = std::fs::remove_file(&db);
    let store = Store::open(&db).await.unwrap();
    let spec =
        BlockSpec::random(7, SerialNumber::parse("BENCH-T-7").unwrap()).with_random_thermal(7);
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
    let set = store
        .run_thermal_set(report.run_id.unwrap())
        .await
        .unwrap()
        .unwrap()
        .set;
    let (mut chi2, mut vectors) = (0.0, 0usize);
    let (mut accel_b, mut gyro_b) = (Vec::new(), Vec::new());
    for (group, out, scale) in [
        (&set.accelerometer, &mut accel_b, 1e3 / 9.80665),
        (&set.gyro, &mut gyro_b, 3600f64.to_degrees()),
    ] {
        let names: Vec<&str> = group
            .model
            .parameters
            .iter()
            .map(|p| p.name.as_str())
            .collect();
        for r in &group.held_out {
            let n = r.residuals.len();
            let c = nalgebra::DMatrix::from_fn(n, n, |i, j| r.covariance[i][j]);
            let v = nalgebra::DVector::from_column_slice(&r.residuals);
            chi2 += v.dot(&c.cholesky().unwrap().solve(&v)) / n as f64;
            vectors += 1;
            for (name, x) in names.iter().zip(&r.residuals) {
                if name.starts_with("b_") {
                    out.push(x * scale);
                }
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    println!(
        "{label}: {} windows, {} held out; held-out mean χ²/n {:.2}, RMS bias residual accel \
         {:.4} mg, gyro {:.3} °/h",
        set.setpoints.len(),
        set.setpoints.iter().filter(|s| s.held_out).count(),
        chi2 / vectors.max(1) as f64,
        rms(&accel_b),
        rms(&gyro_b)
    );
    store.close().await;
    let db_mb = std::fs::metadata(&db).map_or(0.0, |m| m.len() as f64 / 1e6);
    println!(
        "{label}: {:.2} h of block time in {wall_s:.1} s of wall time ({:.0}× real time); \
         database {db_mb:.0} MB",
        block_s / 3600.0,
        block_s / wall_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    one(
        "thermal soak, default block (tau 1800 s), default plan",
        ThermalMethod::Soak,
    )
    .await;
    one(
        "thermal ramp, default block (tau 1800 s), default plan",
        ThermalMethod::Ramp,
    )
    .await;
}
