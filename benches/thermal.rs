//! Thermal benchmark: the whole `thermal` procedure (the default `[thermal]` plan and
//! `[sensors]` steps) on the simulated block in the simulated chamber, direct transport,
//! against the block time it simulates — by the soak method and by the ramp method on the
//! same block, so the two methods' chamber time and held-out residuals compare.
//!
//! Run with `cargo bench --bench thermal`. One run per method of a seeded block with the
//! default thermal behaviour (τ = 30 min); prints the block time simulated (the chamber
//! air's clock, = the chamber time), the wall time and their ratio, the size of the SQLite
//! file, and the held-out residuals: the mean χ²/n of their vectors and the RMS of the
//! accelerometer-bias residuals (mg) and gyro-bias residuals (°/h), and per held-out window
//! its χ²/n, largest z and largest window correction (in the point's u); and what the methods are
//! compared by, each model against the simulated truth at its held-out windows
//! (`tests/station/thermal_truth.rs`): the RMS and largest error of the accelerometer and
//! gyro biases and scale factors, and the mean z² of those errors against the model's u.
//! `STRAPCAL_BENCH_METHOD=soak` or `=ramp` runs one method only;
//! `STRAPCAL_BENCH_RAMP_RATE=1.5` (°C/min) ramps at another rate than the default plan's.

use std::time::Instant;

#[path = "../tests/station/thermal_truth.rs"]
#[allow(dead_code)]
mod thermal_truth;

use strapcal::config::{Config, ThermalMethod};
use strapcal::station::boards::mock_site;
use strapcal::station::{Fixtures, NoProgress, Procedure, RunContext, calibrate_with};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::chamber::{Chamber, SimChamber};
use strapcal_drivers::mock::{AirHandle, AirSettings, BlockSpec, SimBoard, SimDevice};
use strapcal_drivers::rig::{Rig, SimRig};
use strapcal_procedures::sensor::{DEG_PER_H_PER_RAD_PER_S, MG_PER_M_PER_S2};

async fn one(label: &str, method: ThermalMethod) {
    let mut station = Config::default().station;
    station.thermal.method = method;
    if let Some(rate) = std::env::var("STRAPCAL_BENCH_RAMP_RATE")
        .ok()
        .and_then(|r| r.parse().ok())
    {
        station.thermal.ramp_rate_c_per_min = rate;
    }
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
        (&set.accelerometer, &mut accel_b, MG_PER_M_PER_S2),
        (&set.gyro, &mut gyro_b, DEG_PER_H_PER_RAD_PER_S),
    ] {
        let names: Vec<&str> = group
            .model
            .parameters
            .iter()
            .map(|p| p.name.as_str())
            .collect();
        for r in &group.held_out {
            let n = r.residuals.len();
            let (worst, z) = r.z.iter().enumerate().fold((0, 0.0f64), |m, (j, z)| {
                if z.abs() > m.1.abs() { (j, *z) } else { m }
            });
            let correction_u = group
                .window_corrections
                .get(r.point_index)
                .map_or(0.0, |c| {
                    let pt = &group.points[r.point_index];
                    c.iter()
                        .enumerate()
                        .map(|(k, c)| c.abs() / pt.covariance[k][k].sqrt())
                        .fold(0.0, f64::max)
                });
            println!(
                "{label}:   held out at {:.2} °C ({:?}): χ²/n {:.2}, largest z {:+.2} ({}), \
                 largest correction {correction_u:.1} u",
                r.temperature_c,
                r.leg,
                r.chi_squared / n as f64,
                z,
                names[worst]
            );
            chi2 += r.chi_squared / n as f64;
            vectors += 1;
            for (name, x) in names.iter().zip(&r.residuals) {
                if name.starts_with("b_") {
                    out.push(x * scale);
                }
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    // The models against the truth at the held-out windows, on each window's leg.
    let g_unit = config.station.sensors.g_unit_mps2;
    let mut errors: [Vec<f64>; 4] = Default::default();
    let mut z2 = Vec::new();
    for sp in set.setpoints.iter().filter(|s| s.held_out) {
        let truth = thermal_truth::truth_at(&spec, sp, g_unit);
        for (k, group, index_c) in [
            (0, &set.accelerometer, sp.sensor_c[0]),
            (1, &set.gyro, sp.sensor_c[1]),
        ] {
            // A held-out window beyond the fitted range is not verified (range policy).
            let Ok(at) = group.model.evaluate_on(index_c, sp.leg) else {
                continue;
            };
            for (j, p) in group.model.parameters.iter().enumerate() {
                let e = at.values[j] - truth[k][j];
                let diagonal = matches!(
                    p.name.as_str(),
                    "S_xx" | "S_yy" | "S_zz" | "M_xx" | "M_yy" | "M_zz"
                );
                if p.name.starts_with("b_") {
                    errors[2 * k].push(
                        e * if k == 0 {
                            MG_PER_M_PER_S2
                        } else {
                            DEG_PER_H_PER_RAD_PER_S
                        },
                    );
                } else if diagonal {
                    errors[2 * k + 1].push(e * 1e6);
                } else {
                    continue;
                }
                z2.push((e / at.u[j]).powi(2));
            }
        }
    }
    let max_abs = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    println!(
        "{label}: against the truth at the held-out windows — accel bias RMS {:.4} mg (max \
         {:.4}), accel scale RMS {:.2} ppm (max {:.2}), gyro bias RMS {:.3} °/h (max {:.3}), \
         gyro scale RMS {:.2} ppm (max {:.2}); mean z² {:.2} over {}",
        rms(&errors[0]),
        max_abs(&errors[0]),
        rms(&errors[1]),
        max_abs(&errors[1]),
        rms(&errors[2]),
        max_abs(&errors[2]),
        rms(&errors[3]),
        max_abs(&errors[3]),
        z2.iter().sum::<f64>() / z2.len().max(1) as f64,
        z2.len()
    );
    println!(
        "{label}: {} windows, {} held out; held-out mean χ²/n {:.2}, RMS bias residual accel \
         {:.4} mg, gyro {:.3} °/h",
        set.setpoints.len(),
        set.setpoints.iter().filter(|s| s.held_out).count(),
        chi2 / vectors.max(1) as f64,
        rms(&accel_b),
        rms(&gyro_b)
    );
    println!(
        "{label}: the fits' χ²/ν — accelerometers {:.2}, gyros {:.2}, channels {:.2}",
        set.accelerometer.model.birge_ratio.powi(2),
        set.gyro.model.birge_ratio.powi(2),
        set.channels.model.birge_ratio.powi(2)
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
    let only = std::env::var("STRAPCAL_BENCH_METHOD").ok();
    let runs = [("soak", ThermalMethod::Soak), ("ramp", ThermalMethod::Ramp)];
    for (name, method) in runs {
        if only.as_deref().is_none_or(|o| o == name) {
            one(
                &format!("thermal {name}, default block (tau 1800 s), default plan"),
                method,
            )
            .await;
        }
    }
}
