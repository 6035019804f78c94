//! The sensor-level procedures (`accel`, `gyro`, `full`) on the simulated block: statistical
//! honesty over many seeded blocks, the Earth rate, static detection, faults, and the whole
//! `full` procedure over the pty path with the simulated rig and with operator prompts
//! answered by the test.

use nalgebra::Vector3;
use strapcal::config::{Config, StationConfig};
use strapcal::selector::{MockTransport, RigChoice};
use strapcal::station::boards::open_mock_with_rig;
use strapcal::station::{
    NoProgress, Procedure, RunContext, RunReport, calibrate, calibrate_with_rig,
};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::mock::SimBoard;
use strapcal_drivers::mock::{BlockSpec, Pacing, SimDevice};
use strapcal_drivers::rig::{Orientation, RateCommand, Rig, SimRig};

use crate::support::{block, quick_config};

/// The quick configuration with 1 s dwells.
fn sensor_config() -> Config {
    let mut station: StationConfig = quick_config().station;
    station.sensors.dwell_s = 1.0;
    Config::from_station(station).expect("valid configuration")
}

/// Runs `full` on `spec`, direct transport, moved by the simulated rig.
async fn full_on_sim_rig(spec: BlockSpec, config: &Config, store: &Store) -> RunReport {
    let mut opened = open_mock_with_rig(
        spec,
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
        &run(Procedure::Full),
        &NoProgress,
    )
    .await
    .unwrap()
}

fn run(procedure: Procedure) -> RunContext {
    RunContext {
        procedure,
        ..RunContext::default()
    }
}

/// Truth of the simulated block in the station's conversion.
fn truth(spec: &BlockSpec, config: &Config) -> strapcal_drivers::mock::SensorTruth {
    spec.sensor_truth(config.station.sensors.g_unit_mps2)
        .expect("the simulated block has a full triad of each")
}

/// Parameter truths in the estimates' order (accel: S row-major, b; gyro: M, b, G full).
fn accel_truth_vector(t: &strapcal_drivers::mock::SensorTruth) -> Vec<f64> {
    let mut v: Vec<f64> = (0..9)
        .map(|k| t.accel_scale_misalignment[(k / 3, k % 3)])
        .collect();
    v.extend(t.accel_bias_mps2.iter());
    v
}

fn gyro_truth_vector(
    t: &strapcal_drivers::mock::SensorTruth,
    model: strapcal_procedures::sensor::GSensitivityModel,
) -> Vec<f64> {
    let mut v: Vec<f64> = (0..9)
        .map(|k| t.gyro_scale_misalignment[(k / 3, k % 3)])
        .collect();
    v.extend(t.gyro_bias_rad_s.iter());
    let g = &t.gyro_g_sensitivity_rad_s_per_mps2;
    match model {
        strapcal_procedures::sensor::GSensitivityModel::Full => {
            v.extend((0..9).map(|k| g[(k / 3, k % 3)]))
        }
        strapcal_procedures::sensor::GSensitivityModel::PerAxis => {
            v.extend((0..3).map(|i| g[(i, i)]))
        }
    }
    v
}

/// Over many seeded blocks (datasheet-range errors incl. misalignment, datasheet noise, the
/// channel calibration's own errors and a reference that scatters with its certificate),
/// z = (estimate − truth)/u of every accelerometer and gyro parameter must behave like a
/// standard normal variable. Tolerances (the issue's): mean z² in [0.7, 1.4], 95 % coverage
/// in [0.93, 0.97]. 200 seeds × 12 (21) parameters: the sd of mean z² would be ≈ 0.03 for
/// independent z, but the diagonal scale factors of one seed share its reference error (the
/// certificate dominates their u), so fewer independent values count; with 60 seeds single
/// parameters scattered to mean z² 1.45, at 300 seeds the pools gave 1.04 / 1.02.
/// `STRAPCAL_SEEDS` overrides the count for a longer look.
#[tokio::test]
async fn sensor_estimates_are_honest_over_many_seeded_blocks() {
    let seeds = seeds_or(200);
    honesty(&sensor_config(), seeds, 40_000, None).await;
}

/// Issue 10: the same on the rotating simulator at 0°, 48° and 70° (station and block at
/// the same latitude): the horizontal Earth rate turning through the gyros across the table
/// axis is U·cos φ (15.0, 10.0, 5.1 °/h). 40 seeds each here (CI time), the same bands;
/// `STRAPCAL_SEEDS=200` for the figures in docs/rig.md.
#[tokio::test]
async fn sensor_estimates_are_honest_at_three_latitudes_on_a_turning_table() {
    let seeds = seeds_or(40);
    for (i, latitude) in [0.0, 48.0, 70.0].into_iter().enumerate() {
        let mut station = sensor_config().station;
        station.sensors.latitude_deg = latitude;
        let config = Config::from_station(station).unwrap();
        eprintln!("latitude {latitude}°:");
        honesty(&config, seeds, 44_000 + 1000 * i as u64, Some(latitude)).await;
    }
}

/// The same with the 15-parameter accelerometer model (pendulosity χ, 12 edge positions, χ
/// truth 0: the simulated accelerometers have none) and the per-axis gyro g-sensitivity.
/// 60 seeds, the same bands.
#[tokio::test]
async fn pendulosity_and_per_axis_models_are_honest_too() {
    let mut station = sensor_config().station;
    station.sensors.positions = 12;
    station.sensors.accel_model = strapcal::config::AccelModelChoice::Pendulosity;
    station.sensors.g_sensitivity = strapcal::config::GSensitivityChoice::PerAxis;
    honesty(&Config::from_station(station).unwrap(), 60, 43_000, None).await;
}

/// `latitude_deg`: where the simulated blocks are (default: their description's 55°).
/// `STRAPCAL_SEEDS` if set, else `default`.
pub fn seeds_or(default: u64) -> u64 {
    std::env::var("STRAPCAL_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

async fn honesty(config: &Config, seeds: u64, first_seed: u64, latitude_deg: Option<f64>) {
    let config = config.clone();
    let store = Store::open_in_memory().await.unwrap();
    let (mut accel_z, mut gyro_z) = (Vec::new(), Vec::new());
    let mut at_limit = 0u64;
    for seed in 0..seeds {
        let mut spec = block(first_seed + seed);
        if let Some(latitude) = latitude_deg {
            spec.environment.latitude_deg = latitude;
        }
        let t = truth(&spec, &config);
        let report = full_on_sim_rig(spec, &config, &store).await;
        if report.status != RunStatus::Passed {
            // The blocks are drawn up to their datasheet limits (gyro bias ±45 °/h), so a
            // block at the edge may be judged outside its limit, rightly: only that is
            // tolerated, never a verification residual or any other failure.
            let reason = report.reason.clone().unwrap_or_default();
            assert!(
                reason.starts_with("step verification: outside limits:")
                    && !reason.contains("_residual"),
                "seed {}: {:?}",
                first_seed + seed,
                report.reason
            );
            eprintln!("seed {}: {reason}", first_seed + seed);
            at_limit += 1;
            continue;
        }
        let out = report.sensors.expect("sensor output");
        let accel = out.accel.expect("accelerometer estimate");
        let gyro = out.gyro.expect("gyro estimate");
        let accel_truth = accel_truth_vector(&t)
            .into_iter()
            .chain(std::iter::repeat(0.0));
        for (p, truth) in accel.parameters.iter().zip(accel_truth) {
            accel_z.push((p.value - truth) / p.u);
        }
        let gyro_truth = gyro_truth_vector(&t, gyro.g_sensitivity_model);
        assert_eq!(gyro_truth.len(), gyro.parameters.len());
        for (p, truth) in gyro.parameters.iter().zip(gyro_truth) {
            gyro_z.push((p.value - truth) / p.u);
        }
    }
    let mean_sq = |z: &[f64]| z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64;
    let coverage = |z: &[f64]| z.iter().filter(|z| z.abs() <= 1.96).count() as f64 / z.len() as f64;
    let worst = |z: &[f64]| z.iter().fold(0f64, |m, z| m.max(z.abs()));
    assert!(
        at_limit * 50 <= seeds,
        "{at_limit} of {seeds} blocks outside a datasheet limit"
    );
    let passed = (seeds - at_limit) as usize;
    let per_seed = |z: &Vec<f64>| z.len() / passed;
    for (name, z, p) in [
        ("accelerometer", &accel_z, per_seed(&accel_z)),
        ("gyro", &gyro_z, per_seed(&gyro_z)),
    ] {
        let per: Vec<String> = (0..p)
            .map(|k| {
                let zk: Vec<f64> = z.iter().skip(k).step_by(p).copied().collect();
                format!("{:.2}", mean_sq(&zk))
            })
            .collect();
        eprintln!("{name}: mean z² per parameter {}", per.join(" "));
        let per: Vec<String> = (0..p)
            .map(|k| {
                let zk: Vec<f64> = z.iter().skip(k).step_by(p).copied().collect();
                format!("{:.1}", 100.0 * coverage(&zk))
            })
            .collect();
        eprintln!("{name}: 95 % coverage per parameter, % {}", per.join(" "));
        let (m, c) = (mean_sq(z), coverage(z));
        eprintln!(
            "{name}: n = {}, mean z² {m:.3}, 95 % coverage {:.2} %, worst |z| {:.2}",
            z.len(),
            100.0 * c,
            worst(z)
        );
        assert!((0.7..=1.4).contains(&m), "{name}: mean z² {m}");
        assert!((0.93..=0.97).contains(&c), "{name}: coverage {c}");
    }
}

/// The station removes the Earth rate: its gyro bias is within its uncertainty of the truth
/// at 55° N, while the same static readings averaged as if the block did not turn with the
/// Earth are off by the projected Earth rate (several °/h).
#[tokio::test]
async fn earth_rate_is_removed_not_ignored() {
    let config = sensor_config();
    let store = Store::open_in_memory().await.unwrap();
    let spec = block(41_007);
    let t = truth(&spec, &config);
    let report = full_on_sim_rig(spec, &config, &store).await;
    assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
    let out = report.sensors.unwrap();
    let gyro = out.gyro.unwrap();
    let to_deg_h = 180.0 / std::f64::consts::PI * 3600.0;
    let ours = gyro.bias_rad_per_s - t.gyro_bias_rad_s;
    let u = gyro.u_bias_rad_per_s();
    // Ignoring the Earth rate: the bias is the mean static reading less the g-sensitive part.
    let statics: Vec<_> = out
        .means
        .iter()
        .filter(|m| {
            m.spec.is_static()
                && m.spec.use_ == strapcal_procedures::sensor::segments::SegmentUse::Fit
        })
        .collect();
    let g = config.station.sensors.gravity();
    let naive = statics
        .iter()
        .map(|m| {
            let a = -g * m.spec.down_block();
            m.mean_rate_rad_per_s - gyro.g_sensitivity_rad_per_s_per_m_per_s2 * a
        })
        .sum::<Vector3<f64>>()
        / statics.len() as f64;
    let ignored = naive - t.gyro_bias_rad_s;
    eprintln!(
        "gyro bias error: station ({:+.4}, {:+.4}, {:+.4}) °/h (u {:.4} °/h); Earth rate \
         ignored ({:+.3}, {:+.3}, {:+.3}) °/h",
        ours.x * to_deg_h,
        ours.y * to_deg_h,
        ours.z * to_deg_h,
        u.x * to_deg_h,
        ignored.x * to_deg_h,
        ignored.y * to_deg_h,
        ignored.z * to_deg_h
    );
    for i in 0..3 {
        assert!(
            ours[i].abs() < 5.0 * u[i],
            "axis {i}: {} vs u {}",
            ours[i],
            u[i]
        );
    }
    assert!(
        ignored.norm() * to_deg_h > 1.0 && ignored.norm() > 100.0 * u.norm(),
        "ignoring the Earth rate should visibly bias the bias: {ignored:?}"
    );
}

/// A rig that shakes the block during chosen moves: the step is found moving, repeated and
/// recorded; beyond `max_repeats` the run fails naming the step and the axis.
#[tokio::test]
async fn a_moving_step_is_repeated_and_recorded_then_fails_beyond_the_repeat_count() {
    let config = sensor_config();
    let store = Store::open_in_memory().await.unwrap();
    let spec = block(41_100);
    // Channels first (accel needs a current channel set).
    let mut device = SimDevice::new(spec.clone());
    let site = strapcal::station::boards::mock_site(&config);
    let steps = 6 + config.station.sensors.verify_positions;
    let mut rig = SimRig::new(site).with_vibration_on_moves(vec![2], 0.05, 0.0);
    rig.attach(&mut device);
    let mut board = SimBoard::new(device);
    let r = calibrate(
        &mut board,
        &config,
        &store,
        &run(Procedure::Channels),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(r.status, RunStatus::Passed);
    let r = calibrate_with_rig(
        &mut board,
        Some(&mut rig),
        &config,
        &store,
        &run(Procedure::Accel),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(r.status, RunStatus::Passed, "{:?}", r.reason);
    let motion: Vec<_> = r.log.events.iter().filter(|e| e.kind == "motion").collect();
    assert_eq!(motion.len(), 1, "{motion:?}");
    assert!(motion[0].step.starts_with("position 3"), "{:?}", motion[0]);
    assert!(motion[0].message.contains("accel"), "{:?}", motion[0]);
    let stored = store.run_detail(r.run_id.unwrap()).await.unwrap().unwrap();
    assert!(stored.events.iter().any(|e| e.event.kind == "motion"));

    // Shaken on the first recording and on both repeats: fails, nothing new current.
    let mut device = SimDevice::new(spec.clone());
    let mut rig = SimRig::new(site).with_vibration_on_moves(vec![2, steps, steps + 1], 0.05, 0.0);
    rig.attach(&mut device);
    let mut board = SimBoard::new(device);
    let before = store.current_coefficients(&spec.serial).await.unwrap();
    let r = calibrate_with_rig(
        &mut board,
        Some(&mut rig),
        &config,
        &store,
        &run(Procedure::Accel),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(r.status, RunStatus::Failed);
    let reason = r.reason.unwrap();
    assert!(
        reason.contains("position 3") && reason.contains("moving"),
        "{reason}"
    );
    assert!(reason.contains("2 repeat"), "{reason}");
    assert_eq!(
        store.current_coefficients(&spec.serial).await.unwrap(),
        before
    );
}

/// A rig that puts the block down wrong on one move (the operator's mistake).
struct WrongFace {
    inner: SimRig,
    moves: usize,
    wrong_on: usize,
}

#[async_trait::async_trait]
impl Rig for WrongFace {
    async fn move_to(&mut self, orientation: &Orientation) -> strapcal_drivers::Result<()> {
        let o = if self.moves == self.wrong_on {
            Orientation::from_gravity_dir_block(&-orientation.gravity_dir_block(), 0.0)?
        } else {
            *orientation
        };
        self.moves += 1;
        self.inner.move_to(&o).await
    }
    async fn set_rate(&mut self, c: &RateCommand) -> strapcal_drivers::Result<()> {
        self.inner.set_rate(c).await
    }
    async fn stop(&mut self) -> strapcal_drivers::Result<()> {
        self.inner.stop().await
    }
    async fn wait_settled(&mut self) -> strapcal_drivers::Result<()> {
        self.inner.wait_settled().await
    }
    fn describe(&self) -> String {
        "wrong-face test rig".into()
    }
}

#[tokio::test]
async fn wrong_face_up_is_named_and_a_run_without_rig_or_channels_is_refused() {
    let config = sensor_config();
    let store = Store::open_in_memory().await.unwrap();
    let spec = block(41_200);
    let mut device = SimDevice::new(spec.clone());
    let sim = SimRig::new(strapcal::station::boards::mock_site(&config));
    sim.attach(&mut device);
    let mut rig = WrongFace {
        inner: sim,
        moves: 0,
        wrong_on: 4,
    };
    let mut board = SimBoard::new(device);

    // No channel set yet.
    let r = calibrate_with_rig(
        &mut board,
        Some(&mut rig),
        &config,
        &store,
        &run(Procedure::Gyro),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(r.status, RunStatus::Failed);
    let reason = r.reason.unwrap();
    assert!(reason.contains("no channel calibration"), "{reason}");
    // No rig.
    let r = calibrate(
        &mut board,
        &config,
        &store,
        &run(Procedure::Accel),
        &NoProgress,
    )
    .await
    .unwrap();
    assert!(r.reason.unwrap().contains("needs a rig"));

    let r = calibrate(
        &mut board,
        &config,
        &store,
        &run(Procedure::Channels),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(r.status, RunStatus::Passed);
    let r = calibrate_with_rig(
        &mut board,
        Some(&mut rig),
        &config,
        &store,
        &run(Procedure::Accel),
        &NoProgress,
    )
    .await
    .unwrap();
    assert_eq!(r.status, RunStatus::Failed);
    let reason = r.reason.unwrap();
    // Step 5 of the six-position set is +Z down... whichever: the expected and the measured
    // face are both named.
    assert!(reason.contains("position 5"), "{reason}");
    assert!(reason.contains("wrong orientation: expected"), "{reason}");
    assert!(reason.contains("but the block rests with"), "{reason}");
}

#[tokio::test]
async fn a_saturated_sensor_channel_fails_the_step_with_the_channel_named() {
    let config = sensor_config();
    let store = Store::open_in_memory().await.unwrap();
    let mut spec = block(41_300);
    // 60 °/s full scale of the gyro outputs; 80 °/s clips the ADC (10.24 V).
    let mut station = config.station.clone();
    station.sensors.rates_deg_s = vec![10.0, 70.0];
    let config = Config::from_station(station).unwrap();
    spec.serial = strapcal_drivers::SerialNumber::parse("T-SAT").unwrap();
    let r = full_on_sim_rig(spec, &config, &store).await;
    assert_eq!(r.status, RunStatus::Failed);
    let reason = r.reason.unwrap();
    assert!(reason.contains("saturated"), "{reason}");
    assert!(
        reason.contains("rate +70.0 °/s about X") && reason.contains("channel gx"),
        "{reason}"
    );
}

/// Accelerometer z² over seeded blocks whose accelerometer channels random-walk, with the
/// white-noise averaging (`allan_pilot_s = 0`) or with the Allan floor: (mean z² of the
/// scale/misalignment parameters, mean z² of the biases).
async fn drifting_accel_z2(allan_pilot_s: f64, seeds: u64) -> (f64, f64) {
    let mut station = sensor_config().station;
    station.sensors.allan_pilot_s = allan_pilot_s;
    let config = Config::from_station(station).unwrap();
    let store = Store::open_in_memory().await.unwrap();
    let (mut matrix, mut bias) = (Vec::new(), Vec::new());
    for seed in 0..seeds {
        let mut spec = block(42_000 + seed);
        for ch in spec.channels.iter_mut().take(3) {
            ch.drift_v_per_sqrt_s = 2e-6;
        }
        let t = truth(&spec, &config);
        let report = full_on_sim_rig(spec, &config, &store).await;
        // A run the drift made fail its verification is a refusal, not a wrong answer.
        let Some(out) = report.sensors else { continue };
        let accel = out.accel.unwrap();
        for (k, (p, truth)) in accel
            .parameters
            .iter()
            .zip(accel_truth_vector(&t))
            .enumerate()
        {
            let z2 = ((p.value - truth) / p.u).powi(2);
            if k < 9 {
                matrix.push(z2)
            } else {
                bias.push(z2)
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (m, b) = (mean(&matrix), mean(&bias));
    eprintln!(
        "allan_pilot_s = {allan_pilot_s}: {} runs passed of {seeds}; mean z² scale/misalignment \
         {m:.2}, bias {b:.2}",
        bias.len() / 3
    );
    (m, b)
}

/// With 2 µV/√s random walk on the accelerometer channels (σ_A(1 s) ≈ 1.2 µV against a
/// white 0.3–0.9 µV for 1 s of samples), white-noise averaging claims uncertainties far too
/// small. The Allan floor (a 20 s pilot) makes the scale and misalignment uncertainties
/// cover the drift (conservatively: it treats the wander as independent per segment). The
/// biases stay overconfident: the ADC offsets drift between the channel calibration and the
/// sensor steps, which no segment floor can see (noted in docs/configuration.md).
#[tokio::test]
async fn the_allan_pilot_covers_drift_in_the_scale_and_misalignment() {
    let (white_m, white_b) = drifting_accel_z2(0.0, 30).await;
    let (allan_m, allan_b) = drifting_accel_z2(20.0, 30).await;
    assert!(
        white_m > 2.0 && white_b > 3.0,
        "white-noise averaging: {white_m} {white_b}"
    );
    assert!(allan_m <= 1.4, "with the Allan floor, S: mean z² {allan_m}");
    assert!(
        allan_b < white_b,
        "with the Allan floor, b: {allan_b} vs {white_b}"
    );
}
