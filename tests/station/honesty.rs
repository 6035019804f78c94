//! Statistical honesty of the stated uncertainties on the simulated block.
//!
//! Over many seeded blocks (datasheet-range errors, datasheet noise, a reference whose true
//! value scatters with its certificate uncertainty), z = (estimate − truth)/u must behave
//! like a standard normal variable. Tolerances: with n ≈ 1600 offsets the mean of z² has a
//! standard deviation ≈ √(2/n) ≈ 0.035, so [0.85, 1.15] is a > 4σ band around 1; the 95 %
//! coverage has sd ≈ 0.55 %, so [0.93, 0.97] is a ≈ 3.6σ band. Gains share their seed's
//! reference error, so one gain per seed is used (n = 200: sd of mean z² ≈ 0.1, band [0.7, 1.3]).

use strapcal::selector::MockTransport;
use strapcal::station::{NoProgress, RunContext, calibrate};
use strapcal::storage::{RunStatus, Store};

use crate::support::{block, open, quick_config};

const SEEDS: u64 = 200;

#[tokio::test]
async fn z_scores_of_offsets_and_gains_are_standard_normal() {
    let config = quick_config();
    let store = Store::open_in_memory().await.unwrap();
    let (mut offset_z, mut gain_z) = (Vec::new(), Vec::new());
    for seed in 0..SEEDS {
        let spec = block(10_000 + seed);
        let truth = spec.true_channel_coefficients();
        let mut opened = open(spec, MockTransport::Direct, &config).await;
        let report = calibrate(
            opened.board.as_mut(),
            &config,
            &store,
            &RunContext::default(),
            &NoProgress,
        )
        .await
        .unwrap();
        assert_eq!(
            report.status,
            RunStatus::Passed,
            "seed {}: {:?}",
            10_000 + seed,
            report.reason
        );
        let coefficients = report.output.unwrap().coefficients;
        for c in &coefficients {
            let t = truth[c.index as usize];
            offset_z.push((c.offset_v - t.offset_v) / c.offset_u_v);
        }
        let c = &coefficients[(seed % 8) as usize];
        gain_z.push((c.gain - truth[c.index as usize].gain) / c.gain_u);
    }
    let mean_sq = |z: &[f64]| z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64;
    let coverage = |z: &[f64]| z.iter().filter(|z| z.abs() <= 1.96).count() as f64 / z.len() as f64;
    let mean = |z: &[f64]| z.iter().sum::<f64>() / z.len() as f64;
    let (om, oc, ob) = (mean_sq(&offset_z), coverage(&offset_z), mean(&offset_z));
    let (gm, gc) = (mean_sq(&gain_z), coverage(&gain_z));
    eprintln!(
        "offsets: n={} mean z² {om:.3}, 95% coverage {oc:.3}, mean z {ob:.3}",
        offset_z.len()
    );
    eprintln!(
        "gains:   n={} mean z² {gm:.3}, 95% coverage {gc:.3}",
        gain_z.len()
    );
    assert!((0.85..=1.15).contains(&om), "offset mean z² {om}");
    assert!((0.93..=0.97).contains(&oc), "offset coverage {oc}");
    assert!(ob.abs() < 0.15, "offset bias: mean z {ob}");
    assert!((0.7..=1.3).contains(&gm), "gain mean z² {gm}");
    assert!((0.9..=0.99).contains(&gc), "gain coverage {gc}");
}
