//! The noise identification and Greenhall's EDF against allantools 2024.6 (PyPI, in the
//! interop venv of `tests/interop/requirements.txt`) on the same data: the lag-1
//! autocorrelation type at every τ with at least 30 averages, and the EDF of the
//! overlapping Allan and Hadamard variances for every noise type and τ of the grid.

use std::process::Command;

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use serde_json::Value;
use strapcal_procedures::allan::{
    CumulativeSums, DeviationKind, MIN_MEANS, allan_curve, edf_greenhall, identify,
};

use crate::interop::interop_python;

/// 100 001 samples (odd: allantools' ⌊n/m⌋ averages equal strapcal's ⌊(n − 1)/m⌋ for m ≥ 2).
const N: usize = 100_001;

/// Three recordings whose noise types differ: white FM, random-walk FM, white PM.
fn recordings() -> Vec<(&'static str, Vec<f64>)> {
    let mut rng = SmallRng::seed_from_u64(952);
    let white: Vec<f64> = (0..N + 1)
        .map(|_| rng.sample::<f64, _>(StandardNormal))
        .collect();
    let walk = white
        .iter()
        .scan(0.0, |s, w| {
            *s += w;
            Some(*s)
        })
        .take(N)
        .collect();
    let pm = white.windows(2).map(|w| w[1] - w[0]).collect();
    vec![
        ("white FM", white[..N].to_vec()),
        ("random-walk FM", walk),
        ("white PM", pm),
    ]
}

fn peer(samples: &[f64], ms: &[usize], d: u32) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("y.txt");
    let text: String = samples.iter().map(|y| format!("{y:.17e}\n")).collect();
    std::fs::write(&file, text).unwrap();
    let list = ms
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/interop/allan_peer.py");
    let out = Command::new(interop_python())
        .arg(script)
        .arg(&file)
        .arg(list)
        .arg(d.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "allan_peer.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the peer prints JSON")
}

#[test]
fn noise_types_and_greenhall_edf_match_allantools() {
    for (name, y) in recordings() {
        let sums = CumulativeSums::from_samples(y.iter().copied(), 100.0, 0).unwrap();
        for kind in [DeviationKind::Allan, DeviationKind::Hadamard] {
            let d = kind.span() as u32;
            let curve = allan_curve(&sums, kind, 0.95);
            let ms: Vec<usize> = curve.points.iter().map(|p| p.m).collect();
            let identified: Vec<usize> = ms
                .iter()
                .copied()
                .filter(|&m| m >= 2 && N / m >= MIN_MEANS)
                .collect();
            let reply = peer(&y, &ms, d);
            for &m in &identified {
                let theirs = &reply["ids"][m.to_string()];
                let ours = identify(&sums.block_means(m, (N - 1) / m), d).unwrap();
                let their_alpha = theirs[0].as_i64().unwrap() as i32;
                let their_delta = theirs[3].as_f64().unwrap();
                assert_eq!(
                    ours.alpha, their_alpha,
                    "{name} {kind:?} m {m}: α {ours:?} vs allantools {theirs}"
                );
                assert!(
                    (ours.delta - their_delta).abs() < 1e-9,
                    "{name} {kind:?} m {m}: δ {} vs allantools {their_delta}",
                    ours.delta
                );
                assert_eq!(ours.differences as i64, theirs[2].as_i64().unwrap());
                let lowest = if d == 2 { -2 } else { -4 };
                let point = curve.points.iter().find(|p| p.m == m).unwrap();
                assert_eq!(point.noise_alpha, Some(their_alpha.clamp(lowest, 2)));
            }
            let mut compared = 0;
            for &m in &ms {
                for alpha in -4..=2 {
                    let key = alpha.to_string();
                    let Some(theirs) = reply["edf"][m.to_string()].get(&key) else {
                        continue;
                    };
                    let ours = edf_greenhall(alpha, d, m, N + 1, true);
                    match (ours, theirs.as_f64()) {
                        (Some(a), Some(b)) => {
                            assert!(
                                ((a - b) / b).abs() < 1e-9,
                                "{kind:?} α {alpha} m {m}: EDF {a} vs allantools {b}"
                            );
                            compared += 1;
                        }
                        (None, None) => {}
                        // allantools 2024.6 refuses table 2's α = −4 row, which strapcal uses.
                        (Some(_), None) if alpha == -4 => {}
                        (a, b) => panic!("{kind:?} α {alpha} m {m}: EDF {a:?} vs allantools {b:?}"),
                    }
                }
                // The curve's EDF is Greenhall's for the point's noise type.
                let point = curve.points.iter().find(|p| p.m == m).unwrap();
                let alpha = point.noise_alpha.unwrap();
                if let Some(b) = reply["edf"][m.to_string()][alpha.to_string()].as_f64() {
                    assert!(((point.edf - b) / b).abs() < 1e-9, "{name} {kind:?} m {m}");
                }
            }
            assert!(compared > 50, "{kind:?}: only {compared} EDFs compared");
        }
    }
}
