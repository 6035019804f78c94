//! Unit tests of the channel calibration (kept apart to keep `channel.rs` readable).

use super::*;
use crate::stats::RunningStats;

const REF: Reference = Reference {
    value_v: 10.0,
    u_v: 1e-4,
};

fn stage(means: Vec<Vec<f64>>) -> StageData {
    let sample_stats = means.iter().map(|_| RunningStats::new()).collect();
    StageData {
        samples_per_cycle: 1,
        cycle_means_v: means,
        sample_stats,
    }
}

fn est(
    offset_v: f64,
    offset_u_v: f64,
    reference_mean_v: f64,
    reference_mean_u_v: f64,
) -> StageEstimate {
    StageEstimate {
        offset_v,
        offset_u_v,
        reference_mean_v,
        reference_mean_u_v,
        gain: (reference_mean_v - offset_v) / REF.value_v,
    }
}

#[test]
fn stage_estimate_small_example() {
    let zero = stage(vec![vec![0.001, 0.003], vec![0.0, 0.0]]);
    let full = stage(vec![vec![10.1, 10.3], vec![9.9, 9.9]]);
    let e = stage_estimate(&zero, &full, REF).unwrap();
    assert_eq!(e.len(), 2);
    assert!((e[0].offset_v - 0.002).abs() < 1e-15);
    // s(0.001, 0.003) = 0.001·√2, /√2 = 0.001.
    assert!((e[0].offset_u_v - 0.001).abs() < 1e-15);
    assert!((e[0].reference_mean_v - 10.2).abs() < 1e-12);
    assert!((e[0].reference_mean_u_v - 0.1).abs() < 1e-12);
    assert!((e[0].gain - (10.2 - 0.002) / 10.0).abs() < 1e-14);
    assert!((e[1].gain - 0.99).abs() < 1e-14);
}

#[test]
fn stage_estimate_rejects_bad_input() {
    let zero = stage(vec![vec![0.0, 0.0], vec![0.0, 0.0]]);
    let one = stage(vec![vec![10.0, 10.0]]);
    assert!(matches!(
        stage_estimate(&zero, &one, REF),
        Err(ProcedureError::ChannelCountMismatch {
            expected: 2,
            got: 1,
            ..
        })
    ));
    let short = stage(vec![vec![10.0], vec![10.0]]);
    let err = stage_estimate(&zero, &short, REF).unwrap_err();
    assert_eq!(
        err.to_string(),
        "channel 0: 1 complete cycle(s) in reference stage, need at least 2"
    );
    for bad in [
        Reference {
            value_v: 0.0,
            u_v: 0.0,
        },
        Reference {
            value_v: f64::NAN,
            u_v: 0.0,
        },
        Reference {
            value_v: 10.0,
            u_v: -1.0,
        },
    ] {
        assert!(matches!(
            stage_estimate(&zero, &zero, bad),
            Err(ProcedureError::InvalidReference { .. })
        ));
    }
}

#[test]
fn combine_consistent_stages() {
    let stages = vec![
        vec![est(0.001, 0.0001, 10.001, 0.0002)],
        vec![est(0.0011, 0.0001, 10.0012, 0.0002)],
        vec![est(0.0009, 0.0001, 10.0008, 0.0002)],
    ];
    let c = combine_stages(&stages, REF, OutlierRule::default()).unwrap();
    assert!(c.rejections.is_empty());
    let e = c.channels[0];
    assert_eq!(e.stages_used, 3);
    assert!((e.offset_v - 0.001).abs() < 1e-15);
    // u_w = √(3·1e-8)/3 = 1e-4/√3; χ² = 2 < 5.99, so no Birge scaling.
    assert!((e.offset_u_v - 1e-4 / 3f64.sqrt()).abs() < 1e-15);
    assert!(!e.offset_birge_applied);
    assert!((e.offset_birge_ratio - 1.0).abs() < 1e-9, "χ²/(K'−1) = 2/2");
    assert!((e.reference_mean_v - 10.001).abs() < 1e-12);
    assert!((e.gain - 1.0).abs() < 1e-12);
    let u_r = 2e-4 / 3f64.sqrt();
    let u_o = 1e-4 / 3f64.sqrt();
    let expected = ((u_r * u_r + u_o * u_o) / 100.0 + (e.gain * 1e-4 / 10.0).powi(2)).sqrt();
    assert!((e.gain_u - expected).abs() < 1e-15);
    assert!((e.gain_u_reference - 1e-5).abs() < 1e-15);
    assert_eq!(c.details[0].kept_stages, vec![0, 1, 2]);
    assert!(!c.details[0].reference_mean.birge_applied);
}

#[test]
fn combine_rejects_an_outlying_stage_on_one_channel() {
    let good = |d: f64| est(d, 1e-6, 10.0 + d, 1e-6);
    let mut stages: Vec<Vec<StageEstimate>> = [0.0, 0.5e-6, -0.5e-6, 0.2e-6, -0.2e-6]
        .iter()
        .map(|&d| vec![good(d), good(d)])
        .collect();
    stages[3][1].reference_mean_v += 50e-6; // a glitch in channel 1's full-scale stage 3
    let c = combine_stages(&stages, REF, OutlierRule::default()).unwrap();
    assert_eq!(c.rejections.len(), 1);
    let r = &c.rejections[0];
    assert_eq!((r.channel, r.stage, r.quantity), (1, 3, "reference_mean"));
    assert!((r.median_v - 10.0).abs() < 1e-12);
    assert!(r.score > 4.0);
    assert_eq!(c.channels[0].stages_used, 5);
    assert_eq!(c.channels[1].stages_used, 4);
    assert_eq!(c.details[1].kept_stages, vec![0, 1, 2, 4]);
    // The kept stages' offsets: 0, 0.5, −0.5, −0.2 µV → mean −0.05 µV.
    assert!((c.channels[1].offset_v + 0.05e-6).abs() < 1e-15);
    assert!((c.channels[1].gain - 1.0).abs() < 1e-9);
    // A looser rule keeps it.
    let loose = combine_stages(&stages, REF, OutlierRule { threshold: 1e9 }).unwrap();
    assert!(loose.rejections.is_empty());
    assert!(
        loose.details[1].reference_mean.birge_applied,
        "the glitch inflates χ²"
    );
}

#[test]
fn combine_rejects_bad_input() {
    assert!(matches!(
        combine_stages(&[], REF, OutlierRule::default()),
        Err(ProcedureError::Empty { what: "stages" })
    ));
    let ragged = vec![vec![est(0.0, 1e-6, 10.0, 1e-6)], vec![]];
    assert!(combine_stages(&ragged, REF, OutlierRule::default()).is_err());
    let nan = vec![vec![est(f64::NAN, 1e-6, 10.0, 1e-6)]];
    let err = combine_stages(&nan, REF, OutlierRule::default()).unwrap_err();
    assert_eq!(err.to_string(), "channel 0: non-finite value in stage #0");
    let neg = vec![vec![est(0.0, -1e-6, 10.0, 1e-6)]];
    assert!(combine_stages(&neg, REF, OutlierRule::default()).is_err());
    let ok = vec![vec![est(0.0, 1e-6, 10.0, 1e-6)]];
    assert!(combine_stages(&ok, REF, OutlierRule { threshold: -1.0 }).is_err());
}

#[test]
fn covariance_check_reference_and_apply() {
    let stages = vec![vec![est(0.001, 2e-6, 10.001, 1e-6)]; 2];
    let c = combine_stages(&stages, REF, OutlierRule::default()).unwrap();
    let e = c.channels[0];
    // u(ō) = √(2·4e-12)/2 = √2 µV; cov = −2e-12/10.
    assert!((e.offset_gain_covariance(REF) + 2e-13).abs() < 1e-25);
    assert!((e.correct(5.0005) - 4.9995).abs() < 1e-12);
    assert_eq!(apply(0.5, 2.0, 4.5), 2.0);
    assert!((apply(0.001, 1.002, 1.002 * 3.0 + 0.001) - 3.0).abs() < 1e-15);
    let mut es = vec![e; 4];
    es[1].gain = 1.02;
    es[2].gain = f64::NAN;
    es[3].gain = 0.0;
    let flagged = check_reference(&es, 0.01);
    assert_eq!(flagged.len(), 3);
    assert_eq!((flagged[0], flagged[2]), ((1, 1.02), (3, 0.0)));
    assert_eq!(flagged[1].0, 2);
}
