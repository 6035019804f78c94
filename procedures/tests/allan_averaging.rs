//! Averaging chosen from the Allan deviation versus the white-noise choice, on a simulated
//! zero input with white noise plus a random-walk offset (many seeds, printed on failure).
//!
//! Each seed: a noise recording is analysed (Allan curve → IEEE 952 terms) and a pilot of
//! 20 cycles is accumulated; both plans are made; then a calibration is simulated with K
//! alternating zero and full-scale stages (the walk goes on during the full-scale stages)
//! and the error of the averaged zero-stage offset is taken against the offset at the start
//! of the first stage. z = error / predicted u must have rms ≈ 1 for an honest plan.

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_procedures::allan::{
    DeviationKind, analyze, confidence_interval, equivalent_dof, plan_from_allan,
};
use strapcal_procedures::{CycleAccumulator, CyclePlanConfig, plan_cycles};

const RATE_HZ: f64 = 100.0;
const NOISE_V: f64 = 1e-5; // per sample: N = 1 µV/√Hz
const WALK_V_PER_SQRT_S: f64 = 3e-7;
const CFG: CyclePlanConfig = CyclePlanConfig {
    target_offset_u_v: 1e-7,
    min_cycles: 2,
    max_cycles: 2000,
    stages: 5,
};

struct Source {
    rng: SmallRng,
    walk_v: f64,
}

impl Source {
    fn next(&mut self) -> f64 {
        let dt = 1.0 / RATE_HZ;
        let step: f64 = self.rng.sample(StandardNormal);
        self.walk_v += WALK_V_PER_SQRT_S * dt.sqrt() * step;
        let white: f64 = self.rng.sample(StandardNormal);
        self.walk_v + NOISE_V * white
    }
}

/// Error of the zero offset averaged over K alternating stages of n cycles of m samples.
fn calibration_error(src: &mut Source, m: usize, n: usize) -> f64 {
    src.walk_v = 0.0; // the truth: the offset at the start of the first stage
    let (mut sum, mut count) = (0.0, 0usize);
    for _ in 0..CFG.stages {
        for _ in 0..m * n {
            sum += src.next();
            count += 1;
        }
        for _ in 0..m * n {
            src.next(); // full-scale stage: the walk goes on
        }
    }
    sum / count as f64
}

fn rms(z: &[f64]) -> f64 {
    (z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64).sqrt()
}

fn run(samples_per_cycle: usize) -> (Vec<f64>, Vec<f64>, Vec<u64>, bool) {
    let seeds: Vec<u64> = (0..40).map(|i| 7000 + i).collect();
    let (mut z_white, mut z_allan) = (Vec::new(), Vec::new());
    let mut shortened = true;
    for &seed in &seeds {
        let mut src = Source {
            rng: SmallRng::seed_from_u64(seed),
            walk_v: 0.0,
        };
        let recording: Vec<f64> = (0..1 << 16).map(|_| src.next()).collect();
        let noise = analyze(recording, RATE_HZ, "V", 0.95, 0).unwrap();
        let mut pilot = CycleAccumulator::new(1, samples_per_cycle).unwrap();
        for _ in 0..20 * samples_per_cycle {
            pilot.push(&[src.next()]).unwrap();
        }
        let white = plan_cycles(&pilot.finish(), &CFG).unwrap();
        let allan = plan_from_allan(&noise, RATE_HZ, samples_per_cycle, &CFG).unwrap();
        shortened &= allan.cycle_shortened && allan.samples_per_cycle < samples_per_cycle;
        let e_white = calibration_error(&mut src, samples_per_cycle, white.cycles);
        z_white.push(e_white / white.predicted_offset_u_v[0]);
        let e_allan = calibration_error(&mut src, allan.samples_per_cycle, allan.cycles);
        z_allan.push(e_allan / allan.predicted_u);
    }
    eprintln!(
        "M = {samples_per_cycle}: rms z white plan {:.2}, Allan plan {:.2}",
        rms(&z_white),
        rms(&z_allan)
    );
    (z_white, z_allan, seeds, shortened)
}

#[test]
fn white_noise_choice_understates_and_allan_choice_does_not() {
    // τ_c = 1 s, below the Allan minimum (≈ √3·N/K ≈ 5.8 s).
    let (z_white, z_allan, seeds, _) = run(100);
    assert!(
        rms(&z_white) > 3.0,
        "white-noise plan: rms z = {:.2}, expected it to understate (seeds {seeds:?})",
        rms(&z_white)
    );
    let inside = z_allan.iter().filter(|z| z.abs() <= 2.0).count();
    assert!(
        rms(&z_allan) < 1.4 && inside >= 34,
        "Allan plan: rms z = {:.2}, {inside}/40 within 2u (seeds {seeds:?})",
        rms(&z_allan)
    );
}

#[test]
fn cycles_longer_than_the_allan_minimum_are_shortened() {
    // τ_c = 20 s requested, beyond the minimum: M is cut, and the plan stays honest.
    let (_, z_allan, seeds, shortened) = run(2000);
    assert!(
        shortened,
        "every seed's plan should cut M (seeds {seeds:?})"
    );
    let inside = z_allan.iter().filter(|z| z.abs() <= 2.0).count();
    assert!(
        rms(&z_allan) < 1.4 && inside >= 34,
        "Allan plan: rms z = {:.2}, {inside}/40 within 2u (seeds {seeds:?})",
        rms(&z_allan)
    );
}

#[test]
fn white_noise_gives_the_white_plan() {
    let mut rng = SmallRng::seed_from_u64(99);
    let recording: Vec<f64> = (0..1 << 16)
        .map(|_| NOISE_V * rng.sample::<f64, _>(StandardNormal))
        .collect();
    let noise = analyze(recording, RATE_HZ, "V", 0.95, 0).unwrap();
    let plan = plan_from_allan(&noise, RATE_HZ, 100, &CFG).unwrap();
    assert!(!plan.cycle_shortened, "{plan:?}");
    // White: σ_c = σ/√M = 1 µV, N = ⌈(r·σ_c)²/(K·u²)⌉ = ⌈20·r²⌉ with r the curve's upper
    // interval ratio at τ_c = 1 s (≈ 1.045 for Greenhall's ν ≈ 980), within the fit's few %.
    let expected = (20.0 * plan.upper_ratio.powi(2)).ceil() as usize;
    assert!(plan.upper_ratio > 1.0 && plan.upper_ratio < 1.1, "{plan:?}");
    assert!(plan.cycles.abs_diff(expected) <= 2, "{plan:?}");
    assert!(plan.target_reached && plan.predicted_u_upper <= CFG.target_offset_u_v);
}

#[test]
fn greenhall_intervals_shorten_the_dwell_against_a_bound_for_every_noise_type() {
    // White noise, cycles of τ_c = 10 s on a 655 s recording (ν ≈ 95 there), a target that
    // needs ~100 cycles. The same recordings with the intervals of the EDF valid for any
    // noise type (the smallest of SP 1065's simple fits, what strapcal used before) give a
    // wider upper bound on σ_c, so the plan needs more cycles for the same target.
    let cfg = CyclePlanConfig {
        target_offset_u_v: 1.4e-8,
        ..CFG
    };
    let (mut greenhall, mut conservative, mut compared) = (0, 0, 0);
    for seed in 0..20u64 {
        let mut rng = SmallRng::seed_from_u64(500 + seed);
        let recording: Vec<f64> = (0..1 << 16)
            .map(|_| NOISE_V * rng.sample::<f64, _>(StandardNormal))
            .collect();
        let noise = analyze(recording, RATE_HZ, "V", 0.95, 0).unwrap();
        let mut wide = noise.clone();
        let n = noise.samples;
        for p in &mut wide.allan.points {
            p.edf = equivalent_dof(DeviationKind::Allan, n, p.m);
            (p.ci_low, p.ci_high) = confidence_interval(p.dev, p.edf, 0.95);
        }
        let tight = plan_from_allan(&noise, RATE_HZ, 1000, &cfg).unwrap();
        let loose = plan_from_allan(&wide, RATE_HZ, 1000, &cfg).unwrap();
        assert!(
            tight.upper_ratio < loose.upper_ratio,
            "seed {seed}: {tight:?} {loose:?}"
        );
        assert!(
            tight.cycles <= loose.cycles,
            "seed {seed}: {tight:?} {loose:?}"
        );
        // A seed whose fit keeps an insignificant drift term cannot reach the target at all.
        if tight.target_reached && loose.target_reached {
            assert!(
                tight.cycles < loose.cycles,
                "seed {seed}: {tight:?} {loose:?}"
            );
            compared += 1;
            greenhall += tight.cycles;
            conservative += loose.cycles;
        }
    }
    eprintln!(
        "cycles over {compared} seeds: Greenhall intervals {greenhall}, conservative {conservative}"
    );
    assert!(compared >= 8, "only {compared}/20 seeds reach the target");
}
