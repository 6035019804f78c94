//! The streaming [`OctavePass`] against the in-memory analysis ([`analyze`]): the same curves,
//! EDF, intervals and IEEE 952 terms, on recordings of minutes over many seeds; and its
//! integer prefix sums stay exact where they wrap.

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_procedures::allan::{ChannelNoise, OctavePass, analyze};

const RATE_HZ: f64 = 1000.0;
/// 24-bit ADC at ±10 V.
const VOLTS_PER_CODE: f64 = 10.0 / 8_388_608.0;

/// Codes of a 24-bit channel: a large offset, white noise, a rate random walk and a ramp.
fn codes(seed: u64, n: usize) -> Vec<i32> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut walk = 0.0f64;
    (0..n)
        .map(|i| {
            walk += 0.3 * rng.sample::<f64, _>(StandardNormal);
            let white = 40.0 * rng.sample::<f64, _>(StandardNormal);
            let ramp = 1e-4 * i as f64;
            (3_000_000.0 + walk + white + ramp).round() as i32
        })
        .collect()
}

/// Runs the pass with cursors over an in-memory prefix-sum vector (the station's cursors
/// read the same sums from storage).
fn streamed(codes: &[i32]) -> ChannelNoise {
    let n = codes.len();
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0i64);
    for &c in codes {
        prefix.push(prefix.last().unwrap().wrapping_add(i64::from(c)));
    }
    let mut pass = OctavePass::new(n, RATE_HZ, 0).unwrap();
    let offsets = pass.offsets().to_vec();
    let mut sums = vec![0i64; offsets.len()];
    for j in 0..pass.steps() {
        for (s, &off) in sums.iter_mut().zip(&offsets) {
            *s = prefix[(j + off).min(n)];
        }
        pass.push(&sums).unwrap();
    }
    pass.finish(VOLTS_PER_CODE, "V", 0.95).unwrap()
}

/// σ² of `kind` at m with exact integer arithmetic (i128 squares), the reference for both.
fn exact_variance(codes: &[i32], span: usize, m: usize) -> f64 {
    let mut prefix = vec![0i128];
    for &c in codes {
        prefix.push(prefix.last().unwrap() + i128::from(c));
    }
    let n = codes.len();
    let terms = n - span * m + 1;
    let acc: i128 = (0..terms)
        .map(|j| {
            let s = |k: usize| prefix[j + k * m];
            let d = if span == 2 {
                s(2) - 2 * s(1) + s(0)
            } else {
                s(3) - 3 * s(2) + 3 * s(1) - s(0)
            };
            d * d
        })
        .sum();
    let norm = if span == 2 { 2.0 } else { 6.0 };
    acc as f64 * VOLTS_PER_CODE * VOLTS_PER_CODE / (norm * (m * m) as f64 * terms as f64)
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b { 0.0 } else { ((a - b) / b).abs() }
}

#[test]
fn streaming_pass_equals_the_in_memory_analysis_over_seeds() {
    // 3 minutes at 1 kHz, 8 seeds: deviations and intervals to 2e-12 relative, EDF, m and
    // term counts exactly, the terms (a least-squares fit of the points) to 1e-10. The
    // tolerance is the in-memory analysis's own rounding: its f64 sums of volts lose up to
    // ~1.3e-12 at m = 4096 on these drifting channels, while the pass's integer sums agree
    // with exact arithmetic to 1e-14 (`streaming_pass_is_exact`).
    for seed in 0..8 {
        let codes = codes(seed, 180_000);
        let volts = codes.iter().map(|&c| f64::from(c) * VOLTS_PER_CODE);
        let reference = analyze(volts, RATE_HZ, "V", 0.95, 0).unwrap();
        let got = streamed(&codes);
        assert_eq!(got.samples, reference.samples);
        for (g, r) in [
            (&got.allan, &reference.allan),
            (&got.hadamard, &reference.hadamard),
        ] {
            assert_eq!(g.kind, r.kind);
            assert_eq!(g.points.len(), r.points.len(), "seed {seed} {:?}", g.kind);
            for (p, q) in g.points.iter().zip(&r.points) {
                assert_eq!((p.m, p.n_terms), (q.m, q.n_terms), "seed {seed}");
                assert_eq!(p.edf, q.edf, "seed {seed} m {}", p.m);
                assert_eq!(p.tau_s, q.tau_s);
                for (a, b) in [(p.dev, q.dev), (p.ci_low, q.ci_low), (p.ci_high, q.ci_high)] {
                    assert!(
                        rel(a, b) < 2e-12,
                        "seed {seed} {:?} m {}: {a:e} vs {b:e}",
                        g.kind,
                        p.m
                    );
                }
            }
        }
        let (g, r) = (got.terms.unwrap(), reference.terms.unwrap());
        for ((sym, a), (_, b)) in g.named().into_iter().zip(r.named()) {
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert!(
                        rel(a.value, b.value) < 1e-10,
                        "seed {seed} {sym}: {a:?} vs {b:?}"
                    );
                    assert!(rel(a.u, b.u) < 1e-10, "seed {seed} {sym}: {a:?} vs {b:?}");
                    assert_eq!((a.significant, &a.unit), (b.significant, &b.unit));
                }
                (None, None) => {}
                other => panic!("seed {seed} {sym}: {other:?}"),
            }
        }
    }
}

#[test]
fn streaming_pass_is_exact() {
    for seed in [3, 11] {
        let codes = codes(seed, 60_000);
        let got = streamed(&codes);
        for (curve, span) in [(&got.allan, 2), (&got.hadamard, 3)] {
            for p in &curve.points {
                let exact = exact_variance(&codes, span, p.m);
                assert!(
                    rel(p.dev * p.dev, exact) < 1e-14,
                    "seed {seed} span {span} m {}: {:e} vs {exact:e}",
                    p.m,
                    p.dev * p.dev
                );
            }
        }
    }
}

#[test]
fn wrapping_prefix_sums_stay_exact() {
    // A constant code whose prefix sums cross i64::MAX: every difference is still exact, so
    // both deviations are exactly 0 (a plain i64 sum would overflow, an f64 one round).
    let n = 4096usize;
    let code = i64::from(i32::MAX);
    let start = i64::MAX - 1000 * code;
    let mut pass = OctavePass::new(n, RATE_HZ, 0).unwrap();
    let offsets = pass.offsets().to_vec();
    let mut sums = vec![0i64; offsets.len()];
    for j in 0..pass.steps() {
        for (s, &off) in sums.iter_mut().zip(&offsets) {
            *s = start.wrapping_add(code.wrapping_mul(((j + off).min(n)) as i64));
        }
        pass.push(&sums).unwrap();
    }
    let noise = pass.finish(VOLTS_PER_CODE, "V", 0.95).unwrap();
    assert_eq!(noise.allan.points.len(), 12); // m = 1 … 2048
    assert_eq!(noise.hadamard.points.len(), 11); // m = 1 … 1024
    assert!(
        noise
            .allan
            .points
            .iter()
            .chain(&noise.hadamard.points)
            .all(|p| p.dev == 0.0)
    );
}

#[test]
fn offsets_are_the_octave_multiples_and_misuse_is_an_error() {
    let pass = OctavePass::new(13, RATE_HZ, 2).unwrap();
    // m = 1, 2, 4 (2m ≤ 13); 3m ≤ 13 for m = 1, 2, 4.
    assert_eq!(pass.offsets(), &[0, 1, 2, 3, 4, 6, 8, 12]);
    assert_eq!(pass.steps(), 12);
    let mut pass = OctavePass::new(5, RATE_HZ, 2).unwrap();
    assert!(pass.push(&[0, 1]).is_err(), "wrong number of sums");
    let width = pass.offsets().len();
    assert!(
        pass.clone().finish(VOLTS_PER_CODE, "V", 0.95).is_err(),
        "finished before its last step"
    );
    for _ in 0..pass.steps() {
        pass.push(&vec![0; width]).unwrap();
    }
    assert!(pass.push(&vec![0; width]).is_err(), "one step too many");
    assert!(pass.finish(VOLTS_PER_CODE, "V", 0.95).is_ok());
    let e = OctavePass::new(1, RATE_HZ, 4).unwrap_err().to_string();
    assert!(e.contains("channel 4"), "{e}");
    assert!(OctavePass::new(100, 0.0, 0).is_err());
    assert!(OctavePass::new(OctavePass::MAX_SAMPLES + 1, RATE_HZ, 0).is_err());
}
