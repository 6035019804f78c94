//! Allan/Hadamard deviations and IEEE 952 terms against a direct reference implementation
//! and against analytic results (white noise of known density, random walk of known K,
//! quantization of known step, a linear ramp). Statistical claims run over many seeds and
//! failure messages name the seeds.

mod reference;

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_procedures::allan::{
    AllanPoint, CumulativeSums, DeviationKind, NoiseTerm, allan_curve, analyze,
};

const RATE_HZ: f64 = 100.0;

fn gauss(rng: &mut SmallRng) -> f64 {
    rng.sample(StandardNormal)
}

/// White noise of density `n_density` (u/√Hz) plus a rate random walk `k` (u/√s) plus `dc`.
fn white_plus_rw(seed: u64, n: usize, n_density: f64, k: f64, dc: f64) -> Vec<f64> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let dt = 1.0 / RATE_HZ;
    let sd = n_density * RATE_HZ.sqrt(); // discrete σ of one sample = N·√f
    let mut walk = 0.0;
    (0..n)
        .map(|_| {
            walk += k * dt.sqrt() * gauss(&mut rng);
            dc + walk + sd * gauss(&mut rng)
        })
        .collect()
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

#[test]
fn cumulative_sums_equal_the_direct_definition() {
    for (seed, dc) in [(1u64, 0.0), (2, 5.0), (3, -123.4)] {
        let y = white_plus_rw(seed, 3000, 1e-3, 5e-3, dc);
        let sums = CumulativeSums::from_samples(y.iter().copied(), RATE_HZ, 0).unwrap();
        for kind in [DeviationKind::Allan, DeviationKind::Hadamard] {
            let grid = sums.octave_grid(kind);
            let largest = *grid.last().unwrap();
            assert!(kind.span() * largest <= y.len() && kind.span() * largest * 2 > y.len());
            for m in grid {
                let (fast, terms) = sums.variance(kind, m).unwrap();
                let slow = match kind {
                    DeviationKind::Allan => reference::allan_variance(&y, m),
                    DeviationKind::Hadamard => reference::hadamard_variance(&y, m),
                }
                .unwrap();
                assert_eq!(terms, y.len() - kind.span() * m + 1);
                assert!(
                    rel(fast, slow) < 1e-9,
                    "seed {seed} {kind:?} m {m}: {fast} vs {slow}"
                );
            }
        }
    }
}

#[test]
fn bad_input_is_an_error() {
    assert!(CumulativeSums::from_samples([1.0, 2.0], 0.0, 0).is_err());
    assert!(CumulativeSums::from_samples([1.0, 2.0], f64::NAN, 0).is_err());
    assert!(CumulativeSums::from_samples([1.0], 1.0, 0).is_err());
    assert!(CumulativeSums::from_samples([1.0, f64::NAN, 2.0], 1.0, 3).is_err());
    assert!(analyze([1.0, 2.0, 3.0], 1.0, "V", 1.5, 0).is_err());
}

/// |estimate − truth| ≤ 2u over most seeds, ≤ 4u for all; significant in all but a few
/// (the goodness-of-fit test rejects a true model in 1 % of recordings, and then nothing
/// is significant: seed 126 of the white N set is one).
fn check_coverage(label: &str, results: &[(u64, f64, Option<NoiseTerm>)]) {
    let mut inside = 0;
    let not_significant = results
        .iter()
        .filter(|r| r.2.as_ref().is_some_and(|t| !t.significant))
        .count();
    assert!(
        not_significant * 10 <= results.len(),
        "{label}: {not_significant}/{} not significant",
        results.len()
    );
    for (seed, truth, term) in results {
        let t = term
            .as_ref()
            .unwrap_or_else(|| panic!("{label} seed {seed}: term not found"));
        let z = (t.value - truth) / t.u;
        assert!(
            t.u < 0.25 * t.value,
            "{label} seed {seed}: uncertainty {} too large for {}",
            t.u,
            t.value
        );
        assert!(
            z.abs() <= 4.0,
            "{label} seed {seed}: {} ± {} {} vs truth {truth} (z = {z:.2})",
            t.value,
            t.u,
            t.unit
        );
        if z.abs() <= 2.0 {
            inside += 1;
        }
    }
    let seeds: Vec<u64> = results.iter().map(|r| r.0).collect();
    assert!(
        inside as f64 >= 0.85 * results.len() as f64,
        "{label}: only {inside}/{} within 2u (seeds {seeds:?})",
        results.len()
    );
}

#[test]
fn white_noise_density_is_recovered_within_its_uncertainty() {
    let n_density = 2e-5; // V/√Hz
    let results: Vec<_> = (100..130u64)
        .map(|seed| {
            let y = white_plus_rw(seed, 1 << 16, n_density, 0.0, 0.3);
            let noise = analyze(y, RATE_HZ, "V", 0.95, 0).unwrap();
            let terms = noise.terms.unwrap();
            assert_eq!(terms.white_density.as_ref().unwrap().unit, "V/√Hz");
            // The curve's CI at τ = 1 s covers N/√1 most of the time, too.
            (seed, n_density, terms.white_density)
        })
        .collect();
    check_coverage("white N", &results);
}

#[test]
fn white_noise_curve_ci_covers_the_truth() {
    let n_density = 1e-3;
    let (mut inside, mut total) = (0, 0);
    for seed in 200..230u64 {
        let y = white_plus_rw(seed, 1 << 14, n_density, 0.0, 0.0);
        let noise = analyze(y, RATE_HZ, "V", 0.95, 0).unwrap();
        for p in &noise.allan.points {
            let truth = n_density / p.tau_s.sqrt();
            total += 1;
            if p.ci_low <= truth && truth <= p.ci_high {
                inside += 1;
            }
        }
    }
    let frac = inside as f64 / total as f64;
    assert!(
        frac > 0.9,
        "95 % intervals cover {frac:.3} of points (seeds 200..230)"
    );
}

#[test]
fn rate_random_walk_is_recovered_within_its_uncertainty() {
    let k = 1e-4; // V/√s
    let results: Vec<_> = (300..330u64)
        .map(|seed| {
            let y = white_plus_rw(seed, 1 << 17, 1e-4, k, 0.0);
            let terms = analyze(y, RATE_HZ, "V", 0.95, 0).unwrap().terms.unwrap();
            assert_eq!(terms.rate_random_walk.as_ref().unwrap().unit, "V/√s");
            (seed, k, terms.rate_random_walk)
        })
        .collect();
    check_coverage("random walk K", &results);
}

#[test]
fn quantization_of_known_step_is_recovered() {
    // The IEEE 952 quantization: the integrated output θ is quantized with step S and the
    // rate samples are its differences, y_i = (q_{i+1} − q_i)/τ₀, so Q = S/√12 (V·s).
    let step = 1e-3;
    let q_truth = step / 12f64.sqrt();
    let results: Vec<_> = (400..430u64)
        .map(|seed| {
            let mut rng = SmallRng::seed_from_u64(seed);
            let dt = 1.0 / RATE_HZ;
            let mut theta = 0.0;
            let mut last_q = 0.0;
            let y: Vec<f64> = (0..1 << 15)
                .map(|_| {
                    // White rate noise moving θ by 0.6 steps rms per sample: enough that the
                    // quantization errors are close to independent and uniform.
                    theta += 0.6 * step * gauss(&mut rng);
                    let q = (theta / step).round() * step;
                    let v = (q - last_q) / dt;
                    last_q = q;
                    v
                })
                .skip(1)
                .collect();
            let terms = analyze(y, RATE_HZ, "V", 0.95, 0).unwrap().terms.unwrap();
            assert_eq!(terms.quantization.as_ref().unwrap().unit, "V·s");
            (seed, q_truth, terms.quantization)
        })
        .collect();
    check_coverage("quantization Q", &results);
}

#[test]
fn hadamard_of_a_ramp_is_flat_where_allan_is_not() {
    let ramp_v_per_s = 1e-3;
    for seed in 500..510u64 {
        let noise_only = white_plus_rw(seed, 1 << 15, 1e-4, 0.0, 0.0);
        let ramped: Vec<f64> = noise_only
            .iter()
            .enumerate()
            .map(|(i, v)| v + ramp_v_per_s * i as f64 / RATE_HZ)
            .collect();
        let curve = |y: &[f64], kind| {
            let sums = CumulativeSums::from_samples(y.iter().copied(), RATE_HZ, 0).unwrap();
            allan_curve(&sums, kind, 0.95).points
        };
        let h_ramp = curve(&ramped, DeviationKind::Hadamard);
        let h_noise = curve(&noise_only, DeviationKind::Hadamard);
        for (a, b) in h_ramp.iter().zip(&h_noise) {
            assert!(
                rel(a.dev, b.dev) < 1e-6,
                "seed {seed} m {}: {} vs {}",
                a.m,
                a.dev,
                b.dev
            );
        }
        let a_ramp: Vec<AllanPoint> = curve(&ramped, DeviationKind::Allan);
        let last = a_ramp.last().unwrap();
        // At long τ the Allan deviation is the ramp's R·τ/√2, far above the noise.
        assert!(
            rel(last.dev, ramp_v_per_s * last.tau_s / 2f64.sqrt()) < 0.05,
            "seed {seed}"
        );
        assert!(last.dev > 100.0 * h_ramp.last().unwrap().dev, "seed {seed}");
        let terms = analyze(ramped.clone(), RATE_HZ, "V", 0.95, 0)
            .unwrap()
            .terms
            .unwrap();
        let r = terms.rate_ramp.expect("ramp visible");
        assert_eq!(r.unit, "V/s");
        assert!(
            (r.value - ramp_v_per_s).abs() <= 3.0 * r.u,
            "seed {seed}: {r:?}"
        );
    }
}

#[test]
fn white_noise_and_a_crossing_show_no_significant_floor() {
    for seed in 600..620u64 {
        let y = white_plus_rw(seed, 1 << 15, 1e-4, 0.0, 0.0);
        let terms = analyze(y, RATE_HZ, "V", 0.95, 0).unwrap().terms.unwrap();
        assert!(
            terms
                .bias_instability
                .as_ref()
                .is_none_or(|b| !b.significant),
            "seed {seed}: {terms:?}"
        );
        assert!(
            terms
                .rate_random_walk
                .as_ref()
                .is_none_or(|k| !k.significant),
            "seed {seed}"
        );
    }
    // White noise N = 1e-4 V/√Hz and random walk K = 1e-4 V/√s cross near τ = √3 s; the
    // curve turns there without a flat stretch, so no significant floor is reported either.
    let y = white_plus_rw(640, 1 << 17, 1e-4, 1e-4, 0.0);
    let terms = analyze(y, RATE_HZ, "V", 0.95, 0).unwrap().terms.unwrap();
    assert!(
        terms
            .bias_instability
            .as_ref()
            .is_none_or(|b| !b.significant),
        "seed 640: {terms:?}"
    );
}
