//! Sensor-level benchmark: the cost of the sensor procedures' math and of a whole `full`
//! procedure on the simulated block, against the time the block needs on a real rig.
//!
//! Run with `cargo bench --bench sensor`. Median of 7 runs each of:
//! - segment reduction: 10⁶ six-axis samples into `SegmentAccumulator` (per-sample cost);
//! - the fits: `fit_accelerometers` on 24 positions, `fit_gyros` on 24 static positions and
//!   18 rate segments (full 3×3 G), each with the channel terms added;
//! - the whole `full` procedure (channels, 10 positions, 18 rate segments, 2 s each at
//!   1 kHz: 56 s of board time plus the channel calibration) on the direct transport.

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::{Matrix3, Vector3};
use strapcal::config::Config;
use strapcal::selector::{MockTransport, RigChoice};
use strapcal::station::boards::open_mock_with_rig;
use strapcal::station::{NoProgress, Procedure, RunContext, calibrate_with_rig};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::mock::{BlockSpec, Pacing};
use strapcal_drivers::rig::Rig;
use strapcal_procedures::sensor::channel_errors::{ChannelUncertainty, add_to_accel, add_to_gyro};
use strapcal_procedures::sensor::earth::gravity_dir_block;
use strapcal_procedures::sensor::segments::SegmentAccumulator;
use strapcal_procedures::sensor::*;

const REPEATS: usize = 7;

fn median(mut t: Vec<Duration>) -> Duration {
    t.sort();
    t[t.len() / 2]
}

fn time<T>(mut f: impl FnMut() -> T) -> Duration {
    median(
        (0..REPEATS)
            .map(|_| {
                let start = Instant::now();
                black_box(f());
                start.elapsed()
            })
            .collect(),
    )
}

fn main() {
    // Segment reduction.
    let n = 1_000_000;
    let reduce = time(|| {
        let mut acc = SegmentAccumulator::new();
        for i in 0..n {
            let x = (i % 97) as f64 * 1e-6;
            acc.push(
                &Vector3::new(x, -x, 9.81 + x),
                &Vector3::new(1e-5 + x, x, -x),
            );
        }
        acc.count()
    });
    println!(
        "segment reduction: {n} samples in {:.3} s = {:.1} M samples/s",
        reduce.as_secs_f64(),
        n as f64 / reduce.as_secs_f64() / 1e6
    );

    // The fits.
    let site = Site::default();
    let g = site.gravity_m_per_s2().unwrap();
    let u = Vector3::repeat(3e-5);
    let accel_obs: Vec<AccelObservation> = twenty_four_positions()
        .iter()
        .map(|c| AccelObservation {
            gravity_dir_block: gravity_dir_block(c),
            mean_specific_force_m_per_s2: -g * gravity_dir_block(c),
            u_mean_m_per_s2: u,
        })
        .collect();
    let channels = ChannelUncertainty {
        u_offset_reading: [2e-5; 3],
        gain_covariance: Matrix3::repeat(4e-12),
    };
    let accel_cfg = AccelFitConfig {
        gravity_m_per_s2: g,
        model: AccelModel::Linear,
        noise: NoiseSource::Given,
    };
    let accel = time(|| {
        let mut est = fit_accelerometers(&accel_obs, &accel_cfg).unwrap();
        add_to_accel(&mut est, &channels);
        est
    });
    let statics: Vec<GyroStaticObservation> = twenty_four_positions()
        .iter()
        .map(|c| GyroStaticObservation {
            c_block_from_ned: *c,
            mean_rate_rad_per_s: site.earth_rate_block_rad_per_s(c),
            u_mean_rad_per_s: Vector3::repeat(1e-7),
        })
        .collect();
    let rates: Vec<GyroRateObservation> = rate_table_segments(&[0.17, 0.35, 0.52])
        .iter()
        .map(|s| GyroRateObservation {
            table_rate_block_rad_per_s: s.table_rate_block_rad_per_s,
            gravity_dir_block: s.gravity_dir_block,
            mean_rate_rad_per_s: s.table_rate_block_rad_per_s
                - s.gravity_dir_block * site.earth_rate_up_rad_per_s(),
            u_mean_rad_per_s: Vector3::repeat(1e-7),
        })
        .collect();
    let gyro_cfg = GyroFitConfig {
        site,
        g_sensitivity: GSensitivityModel::Full,
        noise: NoiseSource::Given,
    };
    let gyro = time(|| {
        let mut est = fit_gyros(&statics, &rates, &gyro_cfg).unwrap();
        add_to_gyro(&mut est, &channels);
        est
    });
    println!(
        "fit_accelerometers (24 positions, 12 parameters): {:.1} µs",
        accel.as_secs_f64() * 1e6
    );
    println!(
        "fit_gyros (24 static + 18 rate segments, 21 parameters): {:.1} µs",
        gyro.as_secs_f64() * 1e6
    );

    // The whole full procedure on the direct transport (simulated time).
    let rt = tokio::runtime::Runtime::new().unwrap();
    let config = Config::default();
    let full = rt.block_on(async {
        let store = Store::open_in_memory().await.unwrap();
        let mut times = Vec::new();
        for seed in 0..REPEATS as u64 {
            let spec = BlockSpec::random(seed, SerialNumber::parse(&format!("B-{seed}")).unwrap());
            let mut opened = open_mock_with_rig(
                spec,
                MockTransport::Direct,
                &config,
                Pacing::Simulated,
                &RigChoice::Sim,
            )
            .await
            .unwrap();
            let start = Instant::now();
            let report = calibrate_with_rig(
                opened.board.as_mut(),
                opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
                &config,
                &store,
                &RunContext {
                    procedure: Procedure::Full,
                    ..RunContext::default()
                },
                &NoProgress,
            )
            .await
            .unwrap();
            times.push(start.elapsed());
            assert_eq!(report.status, RunStatus::Passed, "{:?}", report.reason);
        }
        median(times)
    });
    let s = &config.station.sensors;
    let steps = 6 + s.verify_positions + 6 * (s.rates_deg_s.len() + s.verify_rates_deg_s.len());
    println!(
        "full procedure (direct transport, default config: {steps} sensor steps × {} s): {:.3} s wall",
        s.dwell_s,
        full.as_secs_f64()
    );
}
