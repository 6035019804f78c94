//! Procedure `thermal` (issue 13, docs/thermal.md) on the simulated block with thermal
//! behaviour in the simulated chamber: the soak method end to end, the stored set and what it
//! compensates, its honesty over seeds against the simulated truth, and the bad input (a
//! chamber that never gets there, an alarm, a lost chamber, an open temperature sensor, a
//! setpoint beyond the chamber).

use strapcal::config::Config;
use strapcal::station::{Fixtures, NoProgress, Procedure, RunContext, RunReport, calibrate_with};
use strapcal::storage::{RunStatus, Store, ThermalSetView};
use strapcal_drivers::chamber::{Chamber, ChamberFaults, HeaterLimit, SimChamber};
use strapcal_drivers::mock::{AirHandle, AirSettings, BlockSpec, SimBoard, SimDevice};
use strapcal_drivers::rig::{Rig, SimRig};

use crate::support::{block, quick_config};
use crate::thermal_truth::channel;
pub use crate::thermal_truth::truth_at;

/// The quick station settings with the thermal soak plan; the sensor steps as in the
/// sensor tests (1 s dwell).
pub fn thermal_config() -> Config {
    let mut station = quick_config().station;
    station.sensors.dwell_s = 1.0;
    station.thermal.soak_window_s = 600.0;
    station.thermal.max_soak_s = 3.0 * 3600.0;
    Config::from_station(station).expect("valid configuration")
}

/// Block `seed` with seeded thermal coefficients, a block that follows the air quickly
/// (τ = 200 s, t2 behind it by 30 s) so the soaks are short in block time.
pub fn thermal_block(seed: u64) -> BlockSpec {
    let mut spec = block(seed).with_random_thermal(seed);
    let thermal = spec.thermal.as_mut().expect("a thermal section");
    thermal.tau_s = 200.0;
    thermal.t2_tau_s = 30.0;
    spec
}

/// What a test gets back: the report and the stored set (if it passed).
pub struct ThermalOutcome {
    pub report: RunReport,
    pub set: Option<ThermalSetView>,
    /// The chamber's clock at the end: block time the run took, s.
    pub chamber_s: f64,
}

/// Block `spec` in the simulated air of a simulated chamber, on the simulated rig of the
/// world `config` describes (latitude, local gravity); the air's handle is the chamber's
/// clock.
pub fn thermal_bench(
    spec: &BlockSpec,
    config: &Config,
) -> (SimBoard, SimRig, SimChamber, AirHandle) {
    let mut device = SimDevice::new(spec.clone());
    let air = AirHandle::new(AirSettings {
        initial_c: spec.environment.temperature_c,
        ..AirSettings::default()
    });
    device.attach_air(&air);
    let rig = SimRig::new(strapcal::station::boards::mock_site(config));
    rig.attach(&mut device);
    let chamber =
        SimChamber::new(air.clone()).with_probe(config.station.thermal.probe_u_c, spec.noise_seed);
    (SimBoard::new(device), rig, chamber, air)
}

/// Runs `thermal` on `spec` in a simulated chamber with `faults`, direct transport.
pub async fn run_thermal(
    spec: BlockSpec,
    config: &Config,
    store: &Store,
    faults: ChamberFaults,
) -> ThermalOutcome {
    let (mut board, mut rig, chamber, clock) = thermal_bench(&spec, config);
    let mut chamber = chamber.with_faults(faults);
    let report = calibrate_with(
        &mut board,
        Fixtures {
            rig: Some(&mut rig as &mut dyn Rig),
            chamber: Some(&mut chamber as &mut dyn Chamber),
        },
        config,
        store,
        &RunContext {
            procedure: Procedure::Thermal,
            ..RunContext::default()
        },
        &NoProgress,
    )
    .await
    .expect("the station itself works");
    let set = match report.run_id {
        Some(id) if report.status == RunStatus::Passed => store
            .run_thermal_set(id)
            .await
            .unwrap()
            .map(|record| record.set),
        _ => None,
    };
    ThermalOutcome {
        report,
        set,
        chamber_s: clock.snapshot().time_s,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_thermal_run_stores_a_current_set_that_compensates_inside_its_range_only() {
    let config = thermal_config();
    let store = Store::open_in_memory().await.unwrap();
    let spec = thermal_block(61_000);
    let serial = spec.serial.clone();
    let out = run_thermal(spec, &config, &store, ChamberFaults::default()).await;
    assert_eq!(
        out.report.status,
        RunStatus::Passed,
        "{:?}",
        out.report.reason
    );
    let set = out.set.expect("a thermal set");
    assert_eq!(set.setpoints.len(), 7);
    assert_eq!(set.setpoints.iter().filter(|s| s.held_out).count(), 1);
    // The calibrated range spans the fitted setpoints (probe-indexed, ±a few tenths).
    assert!(
        (set.range_c[0] + 40.0).abs() < 1.0 && (set.range_c[1] - 60.0).abs() < 1.0,
        "{:?}",
        set.range_c
    );
    // Every model: parameters named, orders 1–3, the shared reference covariance present.
    for g in [&set.accelerometer, &set.gyro, &set.channels] {
        assert!(!g.model.parameters.is_empty());
        assert!(
            g.model
                .parameters
                .iter()
                .all(|p| (1..=3).contains(&p.order))
        );
        assert!(g.model.shared_covariance.is_some());
        assert_eq!(g.held_out.len(), 1);
    }
    assert_eq!(set.accelerometer.model.parameters.len(), 12);
    assert_eq!(set.channels.model.parameters.len(), 16);

    // It is the device's current thermal set, in the coefficients view.
    let view = store.current_coefficients(&serial).await.unwrap().unwrap();
    let thermal = view.thermal.expect("thermal in the coefficients view");
    assert_eq!(Some(thermal.run_id), out.report.run_id);
    assert!(
        view.channels.is_empty(),
        "a thermal run leaves the channel set alone"
    );

    // Compensation at 10 °C gives every parameter with u; outside the range it is refused.
    let at = set.compensate(10.0).unwrap();
    assert_eq!(at.accelerometer.names.len(), 12);
    assert!(at.accelerometer.evaluation.u.iter().all(|u| *u > 0.0));
    let e = set.compensate(75.0).unwrap_err();
    assert!(e.contains("75") && e.contains("accelerometer"), "{e}");

    // The events name each setpoint's soak.
    let detail = store
        .run_detail(out.report.run_id.unwrap())
        .await
        .unwrap()
        .unwrap();
    for sp in [-40.0, 10.0, 60.0] {
        assert!(
            detail
                .events
                .iter()
                .any(|e| e.event.step == format!("soak {sp} °C") && e.event.kind == "soaked"),
            "no soak event at {sp} °C"
        );
    }
}

/// The parameters a thermal set gives at its held-out setpoint against the simulated truth
/// there, and the held-out residuals, over `STRAPCAL_SEEDS` blocks (default 6; the closing
/// note's figure uses 100). The truth is taken at the temperatures the block's sensors were
/// at (their true transfer inverted at the recorded volts, the play hysteresis of a heating
/// approach), so the probe calibration's own error, which fit and use share, cancels.
///
/// Bands: per-parameter 95 % coverage within ±3.5 binomial σ (of the vectors' count) of 0.95,
/// at least ±2 %; the whole-vector mean χ²/n within ±3.5 σ of 1, at least ±0.1. At 100
/// seeds that is 93–97 % and 0.9–1.1, inside the issue's 0.7–1.4.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thermal_sets_are_honest_at_the_held_out_temperature() {
    let seeds = crate::sensors::seeds_or(6);
    let config = thermal_config();
    let g_unit = config.station.sensors.g_unit_mps2;
    let mut truth_tally = Tally::default();
    let mut residual_tally = Tally::default();
    for seed in 0..seeds {
        // Without the play hysteresis: the soak method cannot see it (docs/thermal.md), and
        // an overshoot of the air flips it at random.
        let mut spec = thermal_block(62_000 + seed);
        spec.thermal.as_mut().unwrap().hysteresis_c = 0.0;
        // A store per block: a thermal run keeps ≈ 70 MB of recorded segments.
        let store = Store::open_in_memory().await.unwrap();
        let out = run_thermal(spec.clone(), &config, &store, ChamberFaults::default()).await;
        assert_eq!(
            out.report.status,
            RunStatus::Passed,
            "seed {seed}: {:?}",
            out.report.reason
        );
        let set = out.set.unwrap();
        let held = set.setpoints.iter().position(|s| s.held_out).unwrap();
        let sp = &set.setpoints[held];
        let [accel_truth, gyro_truth, channel_truth] = truth_at(&spec, sp, g_unit);
        for (group, index_c, want) in [
            (&set.accelerometer, sp.sensor_c[0], &accel_truth),
            (&set.gyro, sp.sensor_c[1], &gyro_truth),
            (&set.channels, sp.board_c, &channel_truth),
        ] {
            let at = group.model.evaluate(index_c).unwrap();
            let diff: Vec<f64> = at.values.iter().zip(want).map(|(a, b)| a - b).collect();
            truth_tally.add_vector(&diff, &at.covariance);
            for r in &group.held_out {
                residual_tally.add_vector(&r.residuals, &r.covariance);
            }
        }
    }
    residual_tally.check("held-out compensated residuals");
    truth_tally.check("parameters at the held-out temperature against the truth");
}

/// Per-parameter z and per-vector χ²/n.
#[derive(Default)]
pub struct Tally {
    inside: usize,
    count: usize,
    chi2_per_n: Vec<f64>,
}

impl Tally {
    pub fn add_vector(&mut self, r: &[f64], cov: &[Vec<f64>]) {
        let n = r.len();
        let c = nalgebra::DMatrix::from_fn(n, n, |i, j| cov[i][j]);
        let v = nalgebra::DVector::from_column_slice(r);
        let chol = nalgebra::Cholesky::new(c.clone()).expect("positive definite");
        self.chi2_per_n.push(v.dot(&chol.solve(&v)) / n as f64);
        for i in 0..n {
            let z = r[i] / c[(i, i)].sqrt();
            self.inside += usize::from(z.abs() < 1.96);
            self.count += 1;
        }
    }

    /// Mean χ²/n and 95 % coverage, printed.
    fn figures(&self, what: &str, mean_tol: f64, cov_tol: f64) -> (f64, f64) {
        let coverage = self.inside as f64 / self.count as f64;
        let m = self.chi2_per_n.len() as f64;
        let mean = self.chi2_per_n.iter().sum::<f64>() / m;
        eprintln!(
            "{what}: mean χ²/n {mean:.3} (±{mean_tol:.3}), 95 % coverage {coverage:.4} \
             (±{cov_tol:.4}) over {} parameters in {m} vectors",
            self.count
        );
        (mean, coverage)
    }

    pub fn check(&self, what: &str) {
        let m = self.chi2_per_n.len() as f64;
        // Var(χ²_n / n) = 2/n per vector; n is 12–21 here, 2/12 the widest. At least ±0.1:
        // the models approximate (a cubic in a calibrated, curved index), measured at +8 %
        // over 100 blocks.
        let mean_tol = (3.5 * (2.0 / 12.0 / m).sqrt()).max(0.1);
        // Coverage over correlated z's: the binomial σ of the vectors' count, not the z's; at
        // least ±2 % (the issue's 93–97 %).
        let cov_tol = (3.5 * (0.95 * 0.05 / m).sqrt()).max(0.02);
        let (mean, coverage) = self.figures(what, mean_tol, cov_tol);
        assert!((mean - 1.0).abs() < mean_tol, "{what}: mean χ²/n {mean}");
        assert!(
            (coverage - 0.95).abs() < cov_tol,
            "{what}: coverage {coverage}"
        );
    }

    /// The issue's bands: mean χ²/n in 0.7–1.4 and 95 % coverage in 93–97 %, each widened
    /// by the statistical tolerance of [`Self::check`] where that is wider (few blocks).
    pub fn check_within_issue_bands(&self, what: &str) {
        let m = self.chi2_per_n.len() as f64;
        let mean_tol = 3.5 * (2.0 / 12.0 / m).sqrt();
        let cov_tol = (3.5 * (0.95 * 0.05 / m).sqrt()).max(0.02);
        let (mean, coverage) = self.figures(what, mean_tol, cov_tol);
        assert!(
            (0.7 - mean_tol..=1.4 + mean_tol).contains(&mean),
            "{what}: mean χ²/n {mean}"
        );
        assert!(
            (coverage - 0.95).abs() < cov_tol,
            "{what}: coverage {coverage}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_chamber_that_never_gets_there_aborts_the_run_and_nothing_becomes_current() {
    let mut station = thermal_config().station;
    station.thermal.max_soak_s = 3600.0;
    let config = Config::from_station(station).unwrap();
    let store = Store::open_in_memory().await.unwrap();
    let spec = thermal_block(63_000);
    let serial = spec.serial.clone();
    let faults = ChamberFaults {
        heater_limit: Some(HeaterLimit {
            min_air_c: -25.0,
            max_air_c: 100.0,
        }),
        ..ChamberFaults::default()
    };
    let out = run_thermal(spec, &config, &store, faults).await;
    assert_eq!(out.report.status, RunStatus::Aborted);
    let reason = out.report.reason.unwrap();
    assert!(
        reason.contains("soak -40 °C") && reason.contains("not soaked after"),
        "{reason}"
    );
    assert!(store.current_thermal_set(&serial).await.unwrap().is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_chamber_alarm_or_a_lost_chamber_aborts_the_run_naming_it() {
    let config = thermal_config();
    let store = Store::open_in_memory().await.unwrap();
    let alarm = ChamberFaults {
        alarm_at: Some((1500.0, "door open".into())),
        ..ChamberFaults::default()
    };
    let out = run_thermal(thermal_block(63_100), &config, &store, alarm).await;
    assert_eq!(out.report.status, RunStatus::Aborted);
    let reason = out.report.reason.unwrap();
    assert!(
        reason.contains("door open") && reason.contains("simulated chamber"),
        "{reason}"
    );

    let lost = ChamberFaults {
        disconnect_at_s: Some(1500.0),
        ..ChamberFaults::default()
    };
    let out = run_thermal(thermal_block(63_101), &config, &store, lost).await;
    assert_eq!(out.report.status, RunStatus::Aborted);
    let reason = out.report.reason.unwrap();
    assert!(reason.contains("chamber"), "{reason}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_open_temperature_sensor_fails_the_run_naming_the_channel() {
    let config = thermal_config();
    let store = Store::open_in_memory().await.unwrap();
    let mut spec = thermal_block(63_200);
    // An open sensor: its output pulled to 2.5 V, 250 °C by the nominal transfer.
    let t2 = channel(&spec, "t2");
    if let strapcal_drivers::mock::block::SensorSpec::Temperature { offset_v, .. } =
        &mut spec.channels[t2].sensor
    {
        *offset_v = 2.5;
    }
    let out = run_thermal(spec, &config, &store, ChamberFaults::default()).await;
    assert_eq!(out.report.status, RunStatus::Failed);
    let reason = out.report.reason.unwrap();
    assert!(
        reason.contains("t2") && reason.contains("open or shorted"),
        "{reason}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn setpoints_beyond_the_chamber_or_the_sensors_are_refused_before_anything_starts() {
    // Beyond the sensors: refused when the configuration is loaded.
    let mut station = thermal_config().station;
    station.thermal.setpoints_c.push(85.0);
    let e = Config::from_station(station).unwrap_err().to_string();
    assert!(e.contains("thermal.setpoints_c[7] = 85"), "{e}");

    // Beyond the chamber (its limits: −70 … 180 °C, 5 °C/min): no soak begins.
    let mut station = thermal_config().station;
    station.thermal.ramp_c_per_min = 8.0;
    let config = Config::from_station(station).unwrap();
    let store = Store::open_in_memory().await.unwrap();
    let out = run_thermal(
        thermal_block(63_300),
        &config,
        &store,
        ChamberFaults::default(),
    )
    .await;
    assert_eq!(out.report.status, RunStatus::Aborted);
    let reason = out.report.reason.unwrap();
    assert!(
        reason.contains("thermal plan") && reason.contains("ramp 8"),
        "{reason}"
    );
    let detail = store
        .run_detail(out.report.run_id.unwrap())
        .await
        .unwrap()
        .unwrap();
    assert!(
        !detail
            .events
            .iter()
            .any(|e| e.event.step.starts_with("soak"))
    );
}

/// The compensation figure (issue 13): the block with every temperature coefficient at its
/// datasheet limit (A-30 0.1 mg/°C and 100 ppm/°C, the DNG-15 values of docs/block.md), over
/// −40…+60 °C. At every setpoint the model's bias and scale factors against the truth there:
/// the largest residual within 1 % of the thermal swing of that parameter over the range,
/// for the accelerometers and the gyros; printed with the share within 2u.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn datasheet_maximum_coefficients_are_compensated_to_one_percent_of_their_swing() {
    let config = thermal_config();
    let g_unit = config.station.sensors.g_unit_mps2;
    let store = Store::open_in_memory().await.unwrap();
    let mut spec = block(65_000).with_datasheet_max_thermal();
    let thermal = spec.thermal.as_mut().unwrap();
    thermal.tau_s = 200.0;
    thermal.t2_tau_s = 30.0;
    let out = run_thermal(spec.clone(), &config, &store, ChamberFaults::default()).await;
    assert_eq!(
        out.report.status,
        RunStatus::Passed,
        "{:?}",
        out.report.reason
    );
    let set = out.set.unwrap();
    // Bias (b_x, b_y, b_z at 9..12) and scale (S_xx, S_yy, S_zz / M_xx, … at 0, 4, 8).
    let watched: [(&str, usize, usize, f64, &str); 4] = [
        ("accelerometer bias", 0, 9, 1e3 / 9.80665, "mg"),
        ("accelerometer scale", 0, 0, 1e6, "ppm"),
        (
            "gyro bias",
            1,
            9,
            180.0 / std::f64::consts::PI * 3600.0,
            "°/h",
        ),
        ("gyro scale", 1, 0, 1e6, "ppm"),
    ];
    let (mut within, mut checked) = (0, 0);
    for (what, group, first, scale, unit) in watched {
        let g = if group == 0 {
            &set.accelerometer
        } else {
            &set.gyro
        };
        for axis in 0..3 {
            let k = if first == 0 { 4 * axis } else { first + axis };
            let mut truths = Vec::new();
            let mut worst: f64 = 0.0;
            for sp in &set.setpoints {
                let truth = &truth_at(&spec, sp, g_unit)[group];
                let index_c = sp.sensor_c[group];
                let at = g.model.evaluate(index_c).unwrap();
                let r = at.values[k] - truth[k];
                worst = worst.max(r.abs());
                within += usize::from(r.abs() <= 2.0 * at.u[k]);
                checked += 1;
                truths.push(truth[k]);
            }
            let swing = truths.iter().cloned().fold(f64::MIN, f64::max)
                - truths.iter().cloned().fold(f64::MAX, f64::min);
            eprintln!(
                "{what} {}: thermal swing {:.4} {unit}, largest compensated residual {:.5} {unit} \
                 ({:.3} % of the swing)",
                ["x", "y", "z"][axis],
                swing * scale,
                worst * scale,
                100.0 * worst / swing
            );
            assert!(
                worst <= 0.01 * swing,
                "{what} axis {axis}: {worst} of {swing}"
            );
        }
    }
    let share = within as f64 / checked as f64;
    eprintln!("within 2u: {within} of {checked} ({:.1} %)", 100.0 * share);
    assert!(
        share >= 0.75,
        "only {within} of {checked} residuals within 2u"
    );
}
