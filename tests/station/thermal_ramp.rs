//! Procedure `thermal` by the ramp method (docs/thermal.md, "The ramp method") on the
//! simulated block in the simulated chamber: heating and cooling legs, the hysteresis
//! measured, the model honest against the simulated truth and at the held-out windows over
//! seeds, the chamber time against the soak method's on the same blocks, and a leg that
//! never ends.

use strapcal::config::{Config, ThermalMethod};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::chamber::{ChamberFaults, HeaterLimit};
use strapcal_procedures::thermal::Leg;

use crate::thermal::{Tally, thermal_block, thermal_config, truth_at};

/// The thermal test settings with the ramp method: the default path (−40, +60, back to
/// 25 °C) at 0.5 °C/min on the fast test block (τ = 200 s), a leg ending below 0.1 °C/min.
pub fn ramp_config() -> Config {
    let mut station = thermal_config().station;
    let t = &mut station.thermal;
    t.method = ThermalMethod::Ramp;
    t.ramp_rate_c_per_min = 0.5;
    t.ramp_end_rate_c_per_min = 0.1;
    Config::from_station(station).expect("valid configuration")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ramp_run_measures_both_legs_and_the_hysteresis_and_stores_a_current_set() {
    let config = ramp_config();
    let store = Store::open_in_memory().await.unwrap();
    let mut spec = thermal_block(64_000);
    // A hysteresis large enough to see: 0.5 °C of play.
    spec.thermal.as_mut().unwrap().hysteresis_c = 0.5;
    let serial = spec.serial.clone();
    let out = crate::thermal::run_thermal(spec.clone(), &config, &store, Default::default()).await;
    assert_eq!(
        out.report.status,
        RunStatus::Passed,
        "{:?}",
        out.report.reason
    );
    let set = out.set.expect("a thermal set");
    assert_eq!(set.method, "ramp");
    let heating = set
        .setpoints
        .iter()
        .filter(|s| s.leg == Leg::Heating)
        .count();
    let cooling = set
        .setpoints
        .iter()
        .filter(|s| s.leg == Leg::Cooling)
        .count();
    let held = set.setpoints.iter().filter(|s| s.held_out).count();
    eprintln!(
        "{} windows ({heating} heating, {cooling} cooling, {held} held out), range {:?}, \
         chamber time {:.2} h",
        set.setpoints.len(),
        set.range_c,
        out.chamber_s / 3600.0
    );
    assert!(
        heating >= 8 && cooling >= 8,
        "{heating} heating, {cooling} cooling"
    );
    assert_eq!(held, set.setpoints.len() / 4);
    // The whole path is covered: −40 … +60 °C (plus the self-heating), within a few °C.
    assert!(
        set.range_c[0] < -35.0 && set.range_c[1] > 55.0,
        "{:?}",
        set.range_c
    );
    // One soak where the run started: the one-point sensor calibration.
    assert_eq!(set.probe_soaks.len(), 1);
    assert_eq!(set.temperature_sensors[0].calibration.degrees_of_freedom, 0);

    // The hysteresis is a term of every model, with its u; the accelerometer biases' against
    // the block's play (heating minus cooling = −(b(T+h) − b(T−h))).
    let g_unit = config.station.sensors.g_unit_mps2;
    let h_c = 0.5;
    for group in [&set.accelerometer, &set.gyro, &set.channels] {
        for p in &group.model.parameters {
            let h = p
                .hysteresis
                .as_ref()
                .unwrap_or_else(|| panic!("{} has no hysteresis term", p.name));
            assert!(h.value.is_finite() && h.u > 0.0, "{}: {h:?}", p.name);
            // Its order is the slope's: q − 1 coefficients after h0.
            assert_eq!(h.terms(), p.order, "{}", p.name);
        }
    }
    // The fitted h(T) against the play's effect −(p(T+h) − p(T−h)) at every fitted window,
    // within 4 u(h(T)) (bounded by Σ_j u(h_j)·|T − T0|^j, correlations ignored).
    let t0_c = set.accelerometer.model.t0_c;
    for (i, p) in set.accelerometer.model.parameters.iter().enumerate() {
        if !p.name.starts_with("b_") {
            continue;
        }
        let play = |sp: &strapcal::storage::SetpointView| {
            let (mut lo, mut hi) = (sp.clone(), sp.clone());
            lo.sensor_v[0] -= 0.01 * h_c;
            hi.sensor_v[0] += 0.01 * h_c;
            (lo.leg, hi.leg) = (Leg::Soak, Leg::Soak);
            -(truth_at(&spec, &hi, g_unit)[0][i] - truth_at(&spec, &lo, g_unit)[0][i])
        };
        let h = p.hysteresis.as_ref().unwrap();
        let mut worst: f64 = 0.0;
        for sp in set.setpoints.iter().filter(|s| !s.held_out) {
            let t = sp.sensor_c[0];
            let d = (t - t0_c).abs();
            let u = h.u
                + h.u_higher
                    .iter()
                    .enumerate()
                    .map(|(j, u)| u * d.powi(j as i32 + 1))
                    .sum::<f64>();
            let (fitted, want) = (h.at(t, t0_c), play(sp));
            worst = worst.max((fitted - want).abs() / u);
            assert!(
                (fitted - want).abs() < 4.0 * u,
                "{} at {t:.1} °C: hysteresis {fitted:.3e} ± {u:.1e}, the play's {want:.3e}",
                p.name
            );
        }
        eprintln!(
            "{}: hysteresis at T0 {:.3e} ± {:.1e} m/s², slope {:?}; at the windows within \
             {worst:.2} u of the play's effect",
            p.name, h.value, h.u, h.higher
        );
    }
    let detail = store
        .run_detail(out.report.run_id.unwrap())
        .await
        .unwrap()
        .unwrap();
    assert!(detail.events.iter().any(|e| e.event.kind == "hysteresis"));

    // Current, served, compensating inside its range only.
    let view = store.current_coefficients(&serial).await.unwrap().unwrap();
    assert_eq!(
        view.thermal.expect("thermal").run_id,
        out.report.run_id.unwrap()
    );
    assert!(set.compensate(0.0).is_ok());
    assert!(set.compensate(80.0).is_err());
}

/// The ramp's thermal sets against the simulated truth at their held-out windows and the
/// held-out residuals, over `STRAPCAL_SEEDS` blocks (default 2); bands as the soak method's
/// ([`Tally::check`]). The block's play hysteresis is on: the model's hysteresis term takes
/// it, the truth is taken on each window's own leg, against the model on that leg.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ramp_sets_are_honest_at_the_held_out_windows() {
    let seeds = crate::sensors::seeds_or(2);
    // STRAPCAL_FIRST_SEED splits a long Monte Carlo over processes.
    let first: u64 = std::env::var("STRAPCAL_FIRST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let config = ramp_config();
    let g_unit = config.station.sensors.g_unit_mps2;
    let mut truth_tally = Tally::default();
    let mut residual_tally = Tally::default();
    // χ²/ν of each model's fit: the windows scatter about the model as their covariances say
    // (before the window corrections the gyros' was 60² on the first seed).
    let mut birge2: Vec<f64> = Vec::new();
    for seed in first..first + seeds {
        let spec = thermal_block(64_100 + seed);
        let store = Store::open_in_memory().await.unwrap();
        let out =
            crate::thermal::run_thermal(spec.clone(), &config, &store, Default::default()).await;
        assert_eq!(
            out.report.status,
            RunStatus::Passed,
            "seed {seed}: {:?}",
            out.report.reason
        );
        let set = out.set.unwrap();
        for sp in set.setpoints.iter().filter(|s| s.held_out) {
            let truth = truth_at(&spec, sp, g_unit);
            for (k, (group, index_c)) in [
                (&set.accelerometer, sp.sensor_c[0]),
                (&set.gyro, sp.sensor_c[1]),
                (&set.channels, sp.board_c),
            ]
            .into_iter()
            .enumerate()
            {
                // The model on this window's leg: the mid curve ± h(T)/2, with its u.
                // A held-out window beyond the fitted range is not verified (range policy).
                let Ok(at) = group.model.evaluate_on(index_c, sp.leg) else {
                    continue;
                };
                let diff: Vec<f64> = at
                    .values
                    .iter()
                    .zip(&truth[k])
                    .map(|(a, b)| a - b)
                    .collect();
                truth_tally.add_vector(&diff, &at.covariance);
            }
        }
        for (name, group) in [
            ("accelerometer", &set.accelerometer),
            ("gyro", &set.gyro),
            ("channels", &set.channels),
        ] {
            eprintln!(
                "seed {seed}: {name} model: Birge ratio {:.2} over {} dof",
                group.model.birge_ratio, group.model.degrees_of_freedom,
            );
            birge2.push(group.model.birge_ratio.powi(2));
            for r in &group.held_out {
                residual_tally.add_vector(&r.residuals, &r.covariance);
                let n = r.residuals.len() as f64;
                if r.chi_squared / n > 4.0 {
                    let (k, z) =
                        r.z.iter()
                            .enumerate()
                            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                            .unwrap();
                    eprintln!(
                        "seed {seed}: {name} held-out window at {:.1} °C ({:?}): χ²/n {:.1}, \
                         worst z {z:.1} ({})",
                        r.temperature_c,
                        r.leg,
                        r.chi_squared / n,
                        group.model.parameters[k].name
                    );
                }
            }
        }
    }
    // ν ≥ 200 per fit: σ(χ²/ν) ≤ 0.1. A ramp window's point keeps its own channel
    // calibration's noise as a bound although the shift to the channel model removes it
    // from its scatter (channel_shift.rs), so the fits' χ²/ν and the held-out residuals read
    // below 1: over 100 blocks the fits 0.84 and 0.94 (seeds 0–49, 50–99), the residuals
    // 0.87. The models against the truth read 1.15 there (the soak method's 1.08): both
    // are held to the issue's bands, the fits' mean to 0.7 … 1 + 3.5σ/√m.
    let m = birge2.len() as f64;
    let mean = birge2.iter().sum::<f64>() / m;
    let tol = 3.5 * 0.1 / m.sqrt();
    eprintln!("ramp: mean χ²/ν of the fits {mean:.3} (0.7 … 1 + {tol:.3}) over {m} fits");
    residual_tally.check_within_issue_bands("ramp: held-out compensated residuals");
    truth_tally
        .check_within_issue_bands("ramp: parameters at the held-out windows against the truth");
    assert!(
        (0.7..1.0 + tol).contains(&mean),
        "ramp fits: mean χ²/ν {mean}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_leg_that_never_ends_aborts_the_run_and_nothing_becomes_current() {
    let mut station = ramp_config().station;
    station.thermal.ramp_max_windows_per_leg = 15;
    let config = Config::from_station(station).unwrap();
    let store = Store::open_in_memory().await.unwrap();
    let spec = thermal_block(64_200);
    let serial = spec.serial.clone();
    // The cooling gives out at −20 °C: the first leg, to −40 °C, never gets there.
    let faults = ChamberFaults {
        heater_limit: Some(HeaterLimit {
            min_air_c: -20.0,
            max_air_c: 100.0,
        }),
        ..ChamberFaults::default()
    };
    let out = crate::thermal::run_thermal(spec, &config, &store, faults).await;
    assert_eq!(out.report.status, RunStatus::Aborted);
    let reason = out.report.reason.unwrap();
    assert!(
        reason.contains("ramp leg 1 to -40 °C") && reason.contains("ramp_max_windows_per_leg"),
        "{reason}"
    );
    assert!(store.current_thermal_set(&serial).await.unwrap().is_none());
}
