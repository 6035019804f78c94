//! Allan benchmark: overlapping Allan deviation of 10⁷ samples on the octave grid.
//!
//! Run with `cargo bench --bench allan`. Prints the time to build the cumulative sums and
//! the whole curve (with EDF confidence intervals), median of 5 runs, and checks the result
//! against the direct reference implementation of the test suite
//! (`procedures/tests/reference/mod.rs`): on the full data for m ≤ 8 (the naive loop costs
//! n·m) and on a 2¹⁵-sample subsample for every m of its grid, to 1e-9 relative.

#[path = "../procedures/tests/reference/mod.rs"]
mod reference;

use std::hint::black_box;
use std::time::{Duration, Instant};

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_procedures::allan::{CumulativeSums, DeviationKind, allan_curve};

const SAMPLES: usize = 10_000_000;
const RATE_HZ: f64 = 1000.0;
const REPEATS: usize = 5;

/// White noise of 20 µV plus a random walk of 1 µV/√s around 0 V, seed 5. (On a large offset
/// every y − y₀ would be an exact multiple of one ulp and the sums exact, which would make
/// the reference check trivially exact.)
fn record(n: usize) -> Vec<f64> {
    let mut rng = SmallRng::seed_from_u64(5);
    let mut walk = 0.0;
    let step = 1e-6 / RATE_HZ.sqrt();
    (0..n)
        .map(|_| {
            walk += step * rng.sample::<f64, _>(StandardNormal);
            walk + 20e-6 * rng.sample::<f64, _>(StandardNormal)
        })
        .collect()
}

fn check(y: &[f64], sums: &CumulativeSums, kind: DeviationKind, max_m: usize) -> f64 {
    let mut worst = 0.0f64;
    for m in sums
        .octave_grid(kind)
        .into_iter()
        .take_while(|&m| m <= max_m)
    {
        let fast = sums.variance(kind, m).expect("on the grid").0;
        let slow = match kind {
            DeviationKind::Allan => reference::allan_variance(y, m),
            DeviationKind::Hadamard => reference::hadamard_variance(y, m),
        }
        .expect("on the grid");
        let rel = ((fast - slow) / slow).abs();
        assert!(
            rel < 1e-9,
            "{kind:?} m {m}: {fast} vs reference {slow} ({rel:e})"
        );
        worst = worst.max(rel);
    }
    worst
}

fn main() {
    let y = record(SAMPLES);
    let mut times: Vec<Duration> = Vec::with_capacity(REPEATS);
    let mut points = 0;
    for _ in 0..REPEATS {
        let start = Instant::now();
        let sums = CumulativeSums::from_samples(black_box(&y).iter().copied(), RATE_HZ, 0)
            .expect("finite samples");
        let curve = allan_curve(&sums, DeviationKind::Allan, 0.95);
        times.push(start.elapsed());
        points = black_box(curve.points.len());
    }
    times.sort();
    let t = times[REPEATS / 2].as_secs_f64();
    println!(
        "allan benchmark: {SAMPLES} samples, octave grid of {points} points (m = 1 … 2^{}), median of {REPEATS}",
        points - 1
    );
    println!(
        "  sums + overlapping ADEV + CIs: {:.3} s  ({:.1} Msamples/s)",
        t,
        SAMPLES as f64 / t / 1e6
    );

    let sums = CumulativeSums::from_samples(y.iter().copied(), RATE_HZ, 0).expect("finite");
    let full = check(&y, &sums, DeviationKind::Allan, 8);
    let sub = &y[..1 << 15];
    let sub_sums = CumulativeSums::from_samples(sub.iter().copied(), RATE_HZ, 0).expect("finite");
    let subsample = check(sub, &sub_sums, DeviationKind::Allan, usize::MAX);
    let hadamard = check(sub, &sub_sums, DeviationKind::Hadamard, usize::MAX);
    println!(
        "  reference check (worst relative difference, limit 1e-9): ADEV full data m ≤ 8 {full:.1e}; \
         2^15 subsample all m: ADEV {subsample:.1e}, HDEV {hadamard:.1e}"
    );
}
