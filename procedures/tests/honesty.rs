//! Statistical honesty of the channel calibration: over many simulated blocks with known
//! offsets and gains, the reported standard uncertainties must match the actual errors
//! (z = (estimate − truth)/u has mean z² ≈ 1 and |z| ≤ 1.96 about 95 % of the time), outlying
//! stages must be rejected, and drift must be caught by the Birge scaling.
//!
//! Every simulation is seeded; failure messages name the seeds to replay.

mod sim;

use sim::{Sim, Step};
use strapcal_procedures::{
    CombinedEstimates, CyclePlan, CyclePlanConfig, OutlierRule, Reference, combine_stages,
    plan_cycles, stage_estimate,
};

const CHANNELS: usize = 8;
const M: usize = 100;
const K: usize = 5;
const PILOT_CYCLES: usize = 20;
const NOISE_V: f64 = 20e-6;
/// The certificate: U_ref = 10 V with u = 20 µV. Each seed's true value is drawn from it.
const REFERENCE: Reference = Reference {
    value_v: 10.0,
    u_v: 20e-6,
};
const PLAN: CyclePlanConfig = CyclePlanConfig {
    target_offset_u_v: 1e-6,
    min_cycles: 10,
    max_cycles: 400,
    stages: K,
};

/// One simulated calibration.
struct Run {
    seed: u64,
    sim: Sim,
    true_reference_v: f64,
    plan: CyclePlan,
    combined: CombinedEstimates,
}

/// Pilot, plan, K stages and combination on a block seeded with `seed`; `configure` may add
/// drift or steps before anything is acquired (acquisition 0 is the pilot, stage s is
/// acquisitions 1 + 2s (zero) and 2 + 2s (full scale)).
fn calibrate(seed: u64, configure: impl FnOnce(&mut Sim)) -> Run {
    calibrate_with(seed, OutlierRule::default(), configure)
}

/// [`calibrate`] with a chosen outlier rule.
fn calibrate_with(seed: u64, rule: OutlierRule, configure: impl FnOnce(&mut Sim)) -> Run {
    let mut sim = Sim::new(seed, CHANNELS, NOISE_V);
    let true_reference_v = REFERENCE.value_v + REFERENCE.u_v * sim.normal();
    configure(&mut sim);
    let pilot = sim.acquire(0.0, PILOT_CYCLES, M);
    let plan = plan_cycles(&pilot, &PLAN).unwrap_or_else(|e| panic!("seed {seed}: plan: {e}"));
    sim.reset_drift_average();
    let stages: Vec<_> = (0..K)
        .map(|s| {
            let zero = sim.acquire(0.0, plan.cycles, M);
            let full = sim.acquire(true_reference_v, plan.cycles, M);
            stage_estimate(&zero, &full, REFERENCE)
                .unwrap_or_else(|e| panic!("seed {seed}: stage {s}: {e}"))
        })
        .collect();
    let combined = combine_stages(&stages, REFERENCE, rule)
        .unwrap_or_else(|e| panic!("seed {seed}: combine: {e}"));
    Run {
        seed,
        sim,
        true_reference_v,
        plan,
        combined,
    }
}

/// z-scores with the seed each came from.
#[derive(Default)]
struct Zs {
    z: Vec<f64>,
    seeds: Vec<u64>,
}

impl Zs {
    fn push(&mut self, seed: u64, error: f64, u: f64) {
        self.z.push(error / u);
        self.seeds.push(seed);
    }

    fn mean_z2(&self) -> f64 {
        self.z.iter().map(|z| z * z).sum::<f64>() / self.z.len() as f64
    }

    fn coverage_95(&self) -> f64 {
        self.z.iter().filter(|z| z.abs() <= 1.96).count() as f64 / self.z.len() as f64
    }

    /// The seeds of the three largest |z|, for the failure message.
    fn worst(&self) -> String {
        let mut idx: Vec<usize> = (0..self.z.len()).collect();
        idx.sort_by(|&a, &b| self.z[b].abs().total_cmp(&self.z[a].abs()));
        idx.iter()
            .take(3)
            .map(|&i| format!("seed {} (z = {:.2})", self.seeds[i], self.z[i]))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn assert_honest(&self, what: &str, seeds: &str, z2: (f64, f64), cover: (f64, f64)) {
        let (m, c) = (self.mean_z2(), self.coverage_95());
        let msg = format!(
            "{what} over {seeds} (n = {}): mean z² = {m:.3}, P(|z| ≤ 1.96) = {c:.3}; worst: {}",
            self.z.len(),
            self.worst()
        );
        eprintln!("{msg}");
        assert!(z2.0 <= m && m <= z2.1, "mean z² outside {z2:?}: {msg}");
        assert!(
            cover.0 <= c && c <= cover.1,
            "coverage outside {cover:?}: {msg}"
        );
    }
}

const HONESTY_SEEDS: u64 = 600;

#[test]
fn uncertainties_are_honest_for_white_noise() {
    let seeds = format!("seeds 1..={HONESTY_SEEDS}");
    let (mut offsets, mut gains, mut gain_noise) = (Zs::default(), Zs::default(), Zs::default());
    let mut seeds_with_rejection = Vec::new();
    let mut channels_with_rejection = 0usize;
    for seed in 1..=HONESTY_SEEDS {
        let run = calibrate(seed, |_| {});
        assert_eq!(
            run.plan.cycles, PLAN.min_cycles,
            "seed {seed}: σ_c ≈ 2 µV needs N < 10"
        );
        let ratio = run.true_reference_v / REFERENCE.value_v;
        for (ch, e) in run.combined.channels.iter().enumerate() {
            offsets.push(seed, e.offset_v - run.sim.offsets_v[ch], e.offset_u_v);
            // Given this seed's reference, the gain estimate aims at g·U_true/U_cert and its
            // noise share is √(u²(g) − u²_ref(g)); these are independent across channels.
            let noise_u = (e.gain_u.powi(2) - e.gain_u_reference.powi(2)).sqrt();
            gain_noise.push(seed, e.gain - run.sim.gains[ch] * ratio, noise_u);
        }
        // The full gain error shares the reference's error within a seed: one channel each.
        let ch = (seed % CHANNELS as u64) as usize;
        let e = &run.combined.channels[ch];
        gains.push(seed, e.gain - run.sim.gains[ch], e.gain_u);
        if !run.combined.rejections.is_empty() {
            seeds_with_rejection.push(seed);
        }
        channels_with_rejection += run
            .combined
            .channels
            .iter()
            .filter(|e| e.stages_used < K)
            .count();
    }
    offsets.assert_honest("offsets", &seeds, (0.85, 1.15), (0.93, 0.97));
    gain_noise.assert_honest("gain noise share", &seeds, (0.85, 1.15), (0.93, 0.97));
    // 600 independent values: sd(mean z²) ≈ √(2/600) = 0.058, sd(coverage) ≈ 0.009.
    gains.assert_honest(
        "gains (one channel per seed)",
        &seeds,
        (0.8, 1.2),
        (0.92, 0.975),
    );
    // False alarms on pure white noise. Per channel and quantity the rule fires ~0.3 % of the
    // time (K = 5 and u_s from only N − 1 = 9 degrees of freedom make the scale noisy), so
    // with 8 channels × 2 quantities per seed about 5 % of seeds see one.
    let rate = seeds_with_rejection.len() as f64 / HONESTY_SEEDS as f64;
    let channel_rate = channels_with_rejection as f64 / (HONESTY_SEEDS as f64 * CHANNELS as f64);
    let msg = format!(
        "white noise: {} of {seeds} and {channels_with_rejection} of {} channels saw a \
         rejection; seeds: {seeds_with_rejection:?}",
        seeds_with_rejection.len(),
        HONESTY_SEEDS as usize * CHANNELS
    );
    eprintln!("{msg}");
    assert!(
        channel_rate <= 0.01,
        "too many channels lost a stage: {msg}"
    );
    assert!(rate <= 0.06, "too many seeds saw a rejection: {msg}");
}

#[test]
fn a_step_in_one_stage_is_rejected_and_recorded() {
    const CH: usize = 3;
    const STAGE: usize = 2;
    for seed in 1001..=1030 {
        // A 50 µV step from cycle 5 of stage 2's zero stage until the end of its full-scale
        // stage (e.g. a relay that stuck for a while).
        let step = Step {
            channel: CH,
            acquisition: 1 + 2 * STAGE,
            from_cycle: 5,
            acquisitions: 2,
            height_v: 50e-6,
        };
        let run = calibrate(seed, |sim| sim.steps.push(step));
        assert!(
            run.plan.cycles > 5,
            "seed {seed}: the step must fall inside the stage"
        );
        let rejected: Vec<_> = run
            .combined
            .rejections
            .iter()
            .filter(|r| r.channel == CH && r.stage == STAGE)
            .collect();
        let quantities: Vec<_> = rejected.iter().map(|r| r.quantity).collect();
        assert_eq!(
            quantities,
            ["offset", "reference_mean"],
            "seed {seed}: {:?}",
            run.combined.rejections
        );
        for r in &rejected {
            assert!(
                r.score > OutlierRule::default().threshold,
                "seed {seed}: {r:?}"
            );
            assert!(r.scale_v > 0.0, "seed {seed}: {r:?}");
            assert!((r.value_v - r.median_v).abs() > 20e-6, "seed {seed}: {r:?}");
        }
        let e = &run.combined.channels[CH];
        assert_eq!(e.stages_used, K - 1, "seed {}", run.seed);
        assert!(
            !run.combined.details[CH].kept_stages.contains(&STAGE),
            "seed {seed}"
        );
        let z = (e.offset_v - run.sim.offsets_v[CH]) / e.offset_u_v;
        assert!(
            z.abs() < 4.5,
            "seed {seed}: offset z = {z:.2} after rejecting the step"
        );
        let zg = (e.gain - run.sim.gains[CH] * run.true_reference_v / REFERENCE.value_v)
            / (e.gain_u.powi(2) - e.gain_u_reference.powi(2)).sqrt();
        assert!(
            zg.abs() < 4.5,
            "seed {seed}: gain noise z = {zg:.2} after rejecting the step"
        );
    }
}

/// Offset error z-scores under random-walk drift, against the offset averaged over the
/// whole calibration run (zero and full-scale stages: the value the coefficient stands for).
fn drift_run(
    seeds: std::ops::RangeInclusive<u64>,
    drift_step_v: f64,
    rule: OutlierRule,
) -> DriftResult {
    let mut out = DriftResult {
        seeds: format!("seeds {seeds:?}, drift {drift_step_v:e} V/cycle, {rule:?}"),
        ..DriftResult::default()
    };
    for seed in seeds {
        let run = calibrate_with(seed, rule, |sim| sim.drift_step_v = drift_step_v);
        for (ch, e) in run.combined.channels.iter().enumerate() {
            let error = e.offset_v - run.sim.mean_offset_v(ch);
            out.scaled.push(seed, error, e.offset_u_v);
            out.unscaled
                .push(seed, error, run.combined.details[ch].offset.u_within_v);
            out.applied += usize::from(e.offset_birge_applied);
            out.total += 1;
        }
    }
    out
}

#[derive(Default)]
struct DriftResult {
    seeds: String,
    scaled: Zs,
    unscaled: Zs,
    applied: usize,
    total: usize,
}

impl DriftResult {
    /// Prints and returns a summary naming the seeds.
    fn report(&self) -> String {
        let msg = format!(
            "{}: Birge applied on {}/{}; mean z² scaled {:.3} (worst: {}), unscaled {:.3} \
             (worst: {})",
            self.seeds,
            self.applied,
            self.total,
            self.scaled.mean_z2(),
            self.scaled.worst(),
            self.unscaled.mean_z2(),
            self.unscaled.worst()
        );
        eprintln!("{msg}");
        msg
    }

    fn assert_birge_covers(&self, min_applied: f64) {
        let msg = self.report();
        let applied = self.applied as f64 / self.total as f64;
        assert!(
            applied >= min_applied,
            "Birge scaling rarely applied: {msg}"
        );
        assert!(
            self.scaled.mean_z2() < 1.5,
            "Birge-scaled u too small: {msg}"
        );
        assert!(
            self.unscaled.mean_z2() > 2.0,
            "drift should make u_w overconfident: {msg}"
        );
    }
}

#[test]
fn birge_scaling_covers_random_walk_drift() {
    // Offset random walk of 1 µV per cycle: the stages (≈ 0.6 µV white-noise u each) wander
    // apart by several µV over the run. Rejection is switched off to test the Birge scaling
    // alone: the median/MAD rule treats the wandering end stages as outliers (next test).
    drift_run(2001..=2150, 1e-6, OutlierRule { threshold: 1e9 }).assert_birge_covers(0.9);
}

#[test]
fn default_pipeline_under_drift() {
    // The full pipeline (default rule) under the same 1 µV/cycle drift: the median rule
    // would cut off the wandering end stages of the walk, but a rejection only stands when
    // the remaining stages agree, so the Birge ratio over all stages covers the drift.
    drift_run(2001..=2150, 1e-6, OutlierRule::default()).assert_birge_covers(0.9);
}
