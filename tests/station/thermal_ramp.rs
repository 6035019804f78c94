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
                .unwrap_or_else(|| panic!("{} has no hysteresis term", p.name));
            assert!(h.value.is_finite() && h.u > 0.0, "{}: {h:?}", p.name);
        }
    }
    // A constant h per parameter stands for the play's effect −(p(T+h) − p(T−h)), which
    // varies with the slope of p over the range: its expectation is the average over the
    // fitted windows.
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
        let fitted: Vec<_> = set.setpoints.iter().filter(|s| !s.held_out).collect();
        let want = fitted.iter().map(|sp| play(sp)).sum::<f64>() / fitted.len() as f64;
        let (lo, hi) = fitted
            .iter()
            .map(|sp| play(sp))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
        let h = p.hysteresis.unwrap();
        eprintln!(
            "{}: hysteresis {:.3e} ± {:.1e} m/s², the block's play alone {want:.3e} on average \
             over the windows ({lo:.3e} … {hi:.3e})",
            p.name, h.value, h.u
        );
        // A weighted mean of the windows' effects lies among them (4u for the noise).
        assert!(
            h.value > lo - 4.0 * h.u && h.value < hi + 4.0 * h.u,
            "{}: hysteresis {:.3e} ± {:.1e} outside the play's {lo:.3e} … {hi:.3e}",
            p.name,
            h.value,
            h.u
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
/// held-out residuals, over `STRAPCAL_SEEDS` blocks (default 3); bands as the soak method's
/// ([`Tally::check`]). The block's play hysteresis is on: the model's hysteresis term takes
/// it, the truth is taken on each window's own leg, against the model on that leg.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "not reached yet (issue 13 open): on some blocks the motion test takes a rate \
            step's thermal drift for motion, and the hysteresis holds a direction-dependent \
            offset beyond its u (docs/thermal.md, Limits)"]
async fn ramp_sets_are_honest_at_the_held_out_windows() {
    let seeds = crate::sensors::seeds_or(3);
    let config = ramp_config();
    let g_unit = config.station.sensors.g_unit_mps2;
    let mut truth_tally = Tally::default();
    let mut residual_tally = Tally::default();
    for seed in 0..seeds {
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
        for (w, sp) in set.setpoints.iter().enumerate().filter(|(_, s)| s.held_out) {
            let truth = truth_at(&spec, sp, g_unit);
            for (k, (group, index_c)) in [
                (&set.accelerometer, sp.sensor_c[0]),
                (&set.gyro, sp.sensor_c[1]),
                (&set.channels, sp.board_c),
            ]
            .into_iter()
            .enumerate()
            {
                let at = group.model.evaluate(index_c).unwrap();
                // The model on this window's leg: the mid curve ± h/2.
                let s = sp.leg.sign();
                let diff: Vec<f64> = at
                    .values
                    .iter()
                    .zip(&group.model.parameters)
                    .zip(&truth[k])
                    .map(|((a, p), b)| a + s * p.hysteresis.map_or(0.0, |h| h.value) - b)
                    .collect();
                // The hysteresis term's own u is small next to the curve's; the mid-curve
                // covariance stands for the model's.
                truth_tally.add_vector(&diff, &at.covariance);
                let _ = w;
            }
        }
        for group in [&set.accelerometer, &set.gyro, &set.channels] {
            for r in &group.held_out {
                residual_tally.add_vector(&r.residuals, &r.covariance);
            }
        }
    }
    residual_tally.check("ramp: held-out compensated residuals");
    truth_tally.check("ramp: parameters at the held-out windows against the truth");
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
