//! The motion test on a table that really turns (issue 10): its false-alarm rate over
//! hundreds of rate steps on the rotating simulator, and its power on a deliberately bumped
//! table. The pieces are the station's (`procedures::sensor::segments::SegmentAccumulator`,
//! `procedures::sensor::stillness::detect_motion`), fed from the simulated block turned by
//! the simulated rig, with the station's reference (median static scatter, its degrees of
//! freedom × 2/π) and windows (the static dwell).

use nalgebra::Vector3;
use strapcal_drivers::Board;
use strapcal_drivers::mock::{SimBoard, SimDevice, TableBump};
use strapcal_drivers::rig::{BlockAxis, Orientation, RateCommand, Rig, SimRig};
use strapcal_procedures::sensor::segments::{SegmentAccumulator, SegmentSpec, SegmentUse};
use strapcal_procedures::sensor::stillness::{Stillness, StillnessConfig, detect_motion};
use strapcal_procedures::sensor::turning::Scatter;
use strapcal_procedures::stats::median;

use crate::support::block;

const RATE_HZ: u32 = 1000;
const DWELL: usize = 1000;
const SETTLE: usize = 50;

/// `n` samples of the six sensor channels (ax ay az gx gy gz, volts) after `SETTLE`.
async fn record(board: &mut SimBoard, n: usize) -> Vec<[f64; 6]> {
    let identity = board.identify().await.unwrap();
    board.configure(RATE_HZ, 0x3F).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    while samples.len() < SETTLE + n {
        let room = SETTLE + n - samples.len();
        board.read_samples(&mut samples, room).await.unwrap();
    }
    board.stop_stream().await.unwrap();
    let v = identity.volts_per_code();
    samples[SETTLE..]
        .iter()
        .map(|s| std::array::from_fn(|k| f64::from(s.codes[k]) * v))
        .collect()
}

fn accumulate(spec: &SegmentSpec, samples: &[[f64; 6]]) -> SegmentAccumulator {
    let mut acc = SegmentAccumulator::for_segment(spec, f64::from(RATE_HZ), DWELL as u64);
    for x in samples {
        acc.push(
            &Vector3::new(x[0], x[1], x[2]),
            &Vector3::new(x[3], x[4], x[5]),
        );
    }
    acc
}

/// What one block gave: per rate step, the motion test's verdict on the scatter after the
/// turning Earth rate, and on the raw scatter (the test before issue 10).
struct BlockResult {
    turning: Vec<Stillness>,
    raw: Vec<Stillness>,
}

/// Six static faces (the reference), then ±30 °/s about X, Y and Z, one turn each, on block
/// `seed` at `latitude_deg`; `bump` knocks every rate step.
async fn one_block(
    seed: u64,
    latitude_deg: f64,
    bump: Option<TableBump>,
    config: &StillnessConfig,
) -> BlockResult {
    let mut spec = block(seed);
    spec.environment.latitude_deg = latitude_deg;
    let mut device = SimDevice::new(spec);
    let rig = SimRig::for_device(&mut device);
    let mut rig = match bump {
        Some(b) => rig.with_bump_on_rates((0..6).collect(), b),
        None => rig,
    };
    let mut board = SimBoard::new(device);
    let mut sds: [Vec<f64>; 6] = Default::default();
    let mut dof = 0.0;
    for axis in BlockAxis::ALL {
        for up in [true, false] {
            rig.position(&Orientation::face_up(axis, up)).await.unwrap();
            let samples = record(&mut board, DWELL).await;
            let spec = SegmentSpec {
                id: 0,
                use_: SegmentUse::Fit,
                c_block_from_ned: Orientation::face_up(axis, up).c_block_from_ned(),
                table_rate_block_rad_per_s: Vector3::zeros(),
            };
            let acc = accumulate(&spec, &samples);
            for (k, sd) in sds.iter_mut().enumerate() {
                sd.push(acc.stats()[k].std_dev());
            }
            dof += (DWELL - 1) as f64;
        }
    }
    let noise_sd: [f64; 6] = std::array::from_fn(|k| median(&mut sds[k]).unwrap());
    let noise_dof = [dof * std::f64::consts::FRAC_2_PI; 6];
    let mut out = BlockResult {
        turning: Vec::new(),
        raw: Vec::new(),
    };
    let rate = 30f64.to_radians();
    let n = (std::f64::consts::TAU / rate * f64::from(RATE_HZ)).round() as usize;
    for axis in BlockAxis::ALL {
        for sign in [1.0, -1.0] {
            let o = Orientation::face_up(axis, true);
            rig.position(&o).await.unwrap();
            let command = RateCommand::new(axis, sign * rate).unwrap();
            rig.rotate(&command).await.unwrap();
            let samples = record(&mut board, n).await;
            rig.stop().await.unwrap();
            let spec = SegmentSpec {
                id: 0,
                use_: SegmentUse::Fit,
                c_block_from_ned: o.c_block_from_ned(),
                table_rate_block_rad_per_s: command.rate_vector_block_rad_s(),
            };
            let acc = accumulate(&spec, &samples);
            out.turning
                .push(detect_motion(&acc.scatter(), &noise_sd, &noise_dof, config));
            let raw: [Scatter; 6] = std::array::from_fn(|k| Scatter::of(&acc.stats()[k]));
            out.raw
                .push(detect_motion(&raw, &noise_sd, &noise_dof, config));
        }
    }
    out
}

const LATITUDES: [f64; 3] = [0.0, 48.0, 70.0];

#[tokio::test]
async fn the_motion_test_keeps_its_false_alarm_rate_on_a_turning_table() {
    // α = 0.01 per axis and step, so that the rate is measured, not just bounded: 40 blocks
    // × 6 rate steps = 240 steps, each flagged (on any of its 6 axes) with probability
    // 1 − 0.99⁶ = 5.85 % if the test holds its α: 14.0 expected (sd 3.6). Accepted: 4 … 28
    // (binomial tails below 0.2 % each); fewer would mean a threshold too loose, more one
    // too strict.
    let config = StillnessConfig {
        significance: 0.01,
        max_tilt_deg: 10.0,
    };
    let (mut alarms, mut raw_alarms, mut steps) = (0usize, 0usize, 0usize);
    for seed in 0..40u64 {
        let r = one_block(70_000 + seed, LATITUDES[seed as usize % 3], None, &config).await;
        steps += r.turning.len();
        alarms += r.turning.iter().filter(|s| **s != Stillness::Still).count();
        raw_alarms += r.raw.iter().filter(|s| **s != Stillness::Still).count();
    }
    eprintln!(
        "{steps} rate steps: {alarms} flagged (after the turning Earth rate), {raw_alarms} \
         flagged on the raw scatter"
    );
    assert_eq!(steps, 240);
    assert!(
        (4..=28).contains(&alarms),
        "{alarms} false alarms in {steps} steps at α = 0.01 per axis (14.0 expected)"
    );
    // The test before issue 10 (raw scatter) takes nearly every rate step for motion: the
    // horizontal Earth rate turning across the table axis (at 0°, 48°: always; at 70° the
    // 5 °/h sinusoid still far exceeds the gyro noise).
    assert!(raw_alarms >= steps * 9 / 10, "{raw_alarms} of {steps}");
}

#[tokio::test]
async fn a_bumped_table_is_found_moving() {
    // A 100 ms half-sine rate pulse about the axis across the table axis, 2 s into each
    // one-turn step at 30 °/s, at the station's α = 1e-6: peak 1e-4 rad/s (21 °/h) is seen
    // in every step; the gyro noise of the simulated block is 0.2–0.65 °/h per sample.
    let config = StillnessConfig {
        significance: 1e-6,
        max_tilt_deg: 10.0,
    };
    for (peak_rad_s, min_power) in [(1e-4, 1.0), (3e-5, 0.9)] {
        let bump = TableBump {
            at_s: 2.0,
            duration_s: 0.1,
            peak_rate_rad_s: peak_rad_s,
        };
        let (mut found, mut steps) = (0usize, 0usize);
        for seed in 0..10u64 {
            let r = one_block(
                71_000 + seed,
                LATITUDES[seed as usize % 3],
                Some(bump),
                &config,
            )
            .await;
            steps += r.turning.len();
            found += r.turning.iter().filter(|s| **s != Stillness::Still).count();
        }
        let power = found as f64 / steps as f64;
        eprintln!("bump peak {peak_rad_s:e} rad/s: found moving in {found} of {steps} steps");
        assert!(
            power >= min_power,
            "bump {peak_rad_s:e} rad/s: power {power} < {min_power}"
        );
    }
}
