//! Allan benchmark: overlapping Allan deviation of 10⁷ samples on the octave grid.
//!
//! Run with `cargo bench --bench allan`. Prints the time to build the cumulative sums and
//! the whole curve (with EDF confidence intervals), median of 5 runs, and checks the result
//! against the direct reference implementation of the test suite
//! (`procedures/tests/reference/mod.rs`): on the full data for m ≤ 8 (the naive loop costs
//! n·m) and on a 2¹⁵-sample subsample for every m of its grid, to 1e-9 relative.
//! Then the octave grid of both kinds alone: the fused, blocked, parallel sums of squares
//! (`CumulativeSums::compute_octave_grid`) against the one-level-at-a-time single loop they
//! replaced (copied below as `direct_variance`), equal to 1e-12 relative at every m.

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

/// The previous implementation (one level at a time, one running sum, SP 1065 eqs. 10 and
/// 18 on the prefix sums), kept here as the speed and accuracy baseline.
fn direct_variance(s: &[f64], kind: DeviationKind, m: usize) -> f64 {
    let n = s.len() - 1;
    let terms = n - kind.span() * m + 1;
    let mut acc = 0.0f64;
    match kind {
        DeviationKind::Allan => {
            for j in 0..terms {
                let d = s[j + 2 * m] - 2.0 * s[j + m] + s[j];
                acc += d * d;
            }
        }
        DeviationKind::Hadamard => {
            for j in 0..terms {
                let d = s[j + 3 * m] - 3.0 * s[j + 2 * m] + 3.0 * s[j + m] - s[j];
                acc += d * d;
            }
        }
    }
    let norm = match kind {
        DeviationKind::Allan => 2.0,
        DeviationKind::Hadamard => 6.0,
    };
    acc / (norm * (m * m) as f64 * terms as f64)
}

/// Median of `REPEATS` runs of `f`, seconds.
fn median_s(mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..REPEATS)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[REPEATS / 2]
}

/// The prefix sums S_k = Σ_{i<k} (y_i − y₀), Kahan-compensated, as `SumsBuilder` builds them.
fn prefix_sums(y: &[f64]) -> Vec<f64> {
    let (mut sum, mut carry) = (0.0f64, 0.0f64);
    let y0 = y[0];
    let mut s = Vec::with_capacity(y.len() + 1);
    s.push(0.0);
    for &v in y {
        let term = (v - y0) - carry;
        let next = sum + term;
        carry = (next - sum) - term;
        sum = next;
        s.push(next);
    }
    s
}

/// The octave grid of both kinds: the new sums against [`direct_variance`].
fn octave_grid(y: &[f64]) {
    let sums = CumulativeSums::from_samples(y.iter().copied(), RATE_HZ, 0).expect("finite");
    let prefix = prefix_sums(y);
    let kinds = [DeviationKind::Allan, DeviationKind::Hadamard];
    let old = median_s(|| {
        for kind in kinds {
            for m in sums.octave_grid(kind) {
                black_box(direct_variance(black_box(&prefix), kind, m));
            }
        }
    });
    let new = median_s(|| {
        let fresh = sums.clone();
        fresh.compute_octave_grid();
        black_box(&fresh);
    });
    let mut worst = 0.0f64;
    for kind in kinds {
        for m in sums.octave_grid(kind) {
            let fast = sums.variance(kind, m).expect("on the grid").0;
            let slow = direct_variance(&prefix, kind, m);
            let rel = ((fast - slow) / slow).abs();
            assert!(
                rel <= 1e-12,
                "{kind:?} m {m}: {fast} vs direct {slow} ({rel:e})"
            );
            worst = worst.max(rel);
        }
    }
    println!(
        "  octave grid, Allan + Hadamard ({} + {} levels), median of {REPEATS}: direct loops \
         {old:.3} s, fused/blocked on {} threads {new:.3} s ({:.1}×); worst relative difference \
         {worst:.1e} (limit 1e-12)",
        sums.octave_grid(DeviationKind::Allan).len(),
        sums.octave_grid(DeviationKind::Hadamard).len(),
        rayon::current_num_threads(),
        old / new
    );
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
    octave_grid(&y);
}
