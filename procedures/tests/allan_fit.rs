//! The IEEE 952 term fit over many seeds (docs/noise.md): the goodness-of-fit test's
//! false rejections, the false-alarm rate of "significant" on data without the term, B on
//! true flicker noise, K on short records, and a model that cannot fit being reported so.
//!
//! The stated rates (docs/noise.md): a term absent from the data is called significant in at
//! most 2.5 % of recordings (its test is one-sided at a nominal 0.5 %, z = 2.576; the
//! measured rates are 0–2 %); the fit test rejects a true model on the whole curve in at most
//! 1.5 % (nominal level 1 %). A count over S seeds passes when it is at most that fraction of
//! S. Coverage claims ("within 2u in ~95 %") pass at ≥ 180 of 200 seeds (a 95 % rate gives
//! fewer in 0.1 % of sets). Every test prints its measured figures
//! (`cargo test --test allan_fit -- --nocapture`).

mod noise_gen;

use noise_gen::{Gen, sum};
use strapcal_procedures::allan::{NoiseTerms, analyze};

const RATE_HZ: f64 = 100.0;

/// 2.5 % of 400 and of 200 seeds: the stated false-alarm rate of "significant".
const FALSE_ALARM_OF_400: usize = 10;
const FALSE_ALARM_OF_200: usize = 5;
/// 1.5 % of 400 and of 200 seeds: the stated false rejection of the whole-curve fit test.
const REJECTED_OF_400: usize = 6;
const REJECTED_OF_200: usize = 3;

fn terms(y: Vec<f64>) -> NoiseTerms {
    analyze(y, RATE_HZ, "V", 0.95, 0).unwrap().terms.unwrap()
}

/// The model failed on the whole curve (whether or not a trimmed range then fits).
fn whole_rejected(t: &NoiseTerms) -> bool {
    let fit = t.fit.as_ref().unwrap();
    !fit.fits || fit.whole_curve.is_some()
}

fn significant(t: &NoiseTerms) -> [bool; 5] {
    let named = t.named();
    std::array::from_fn(|i| named[i].1.is_some_and(|t| t.significant))
}

#[test]
fn on_white_noise_the_fit_and_the_absent_terms_stay_within_their_false_alarm_rates() {
    let seeds = 400u64;
    let (mut rejected, mut alarms) = (0, [0usize; 5]);
    for seed in 0..seeds {
        let mut g = Gen::new(seed, RATE_HZ);
        let t = terms(g.white(1 << 14, 2e-5));
        rejected += usize::from(whole_rejected(&t));
        for (a, s) in alarms.iter_mut().zip(significant(&t)) {
            *a += usize::from(s);
        }
    }
    println!(
        "white noise, {seeds} seeds of 2^14: fit rejected {rejected}, significant Q N B K R {alarms:?}"
    );
    assert!(
        rejected <= REJECTED_OF_400,
        "fit rejected in {rejected}/{seeds}"
    );
    for (name, a) in ["Q", "B", "K", "R"]
        .iter()
        .zip([alarms[0], alarms[2], alarms[3], alarms[4]])
    {
        assert!(
            a <= FALSE_ALARM_OF_400,
            "{name} significant in {a}/{seeds} recordings without it"
        );
    }
    assert!(
        alarms[1] + 10 >= seeds as usize,
        "N significant in only {}/{seeds}",
        alarms[1]
    );
}

#[test]
fn on_white_noise_and_random_walk_no_bias_instability_is_found() {
    let seeds = 200u64;
    let (mut rejected, mut alarms, mut k_found) = (0, [0usize; 5], 0);
    for seed in 0..seeds {
        let mut g = Gen::new(10_000 + seed, RATE_HZ);
        // N = 1e-4 V/√Hz and K = 1e-4 V/√s cross at τ = √3 s, mid-curve.
        let y = sum(&[g.white(1 << 15, 1e-4), g.random_walk(1 << 15, 1e-4)]);
        let t = terms(y);
        rejected += usize::from(whole_rejected(&t));
        let s = significant(&t);
        for (a, s) in alarms.iter_mut().zip(s) {
            *a += usize::from(s);
        }
        k_found += usize::from(s[3]);
    }
    println!(
        "white + RW, {seeds} seeds of 2^15: fit rejected {rejected}, significant Q N B K R {alarms:?}"
    );
    assert!(
        rejected <= REJECTED_OF_200,
        "fit rejected in {rejected}/{seeds}"
    );
    assert!(
        alarms[2] <= FALSE_ALARM_OF_200,
        "B significant in {}/{seeds} recordings without it",
        alarms[2]
    );
    assert!(
        alarms[0] <= FALSE_ALARM_OF_200 && alarms[4] <= FALSE_ALARM_OF_200,
        "Q or R: {alarms:?}"
    );
    assert!(
        k_found + 7 >= seeds as usize,
        "K significant in only {k_found}/{seeds}"
    );
}

#[test]
fn on_true_flicker_noise_b_is_within_2u_in_95_percent_of_seeds() {
    let (seeds, b_true) = (200u64, 5e-5);
    let (mut inside, mut found, mut ratio, mut rejected) = (0, 0, 0.0, 0);
    for seed in 0..seeds {
        let mut g = Gen::new(20_000 + seed, RATE_HZ);
        let y = sum(&[g.white(1 << 15, 2e-5), g.flicker(1 << 15, b_true)]);
        let t = terms(y);
        rejected += usize::from(whole_rejected(&t));
        if let Some(b) = t.bias_instability.as_ref().filter(|b| b.significant) {
            found += 1;
            ratio += b.value / b_true;
            inside += usize::from((b.value - b_true).abs() <= 2.0 * b.u);
        }
    }
    let mean_ratio = ratio / found.max(1) as f64;
    println!(
        "white + Kasdin flicker, {seeds} seeds of 2^15: B significant {found}, within 2u {inside}, \
         mean B/truth {mean_ratio:.4}, fit rejected {rejected}"
    );
    assert!(
        found + 7 >= seeds as usize,
        "B significant in only {found}/{seeds}"
    );
    assert!(
        inside >= 180,
        "B within 2u of the truth in only {inside}/{seeds}"
    );
    assert!((mean_ratio - 1.0).abs() < 0.02, "mean B/truth {mean_ratio}");
    assert!(
        rejected <= REJECTED_OF_200,
        "fit rejected in {rejected}/{seeds}"
    );
}

#[test]
fn k_on_short_records_is_unbiased_within_its_uncertainty() {
    // 10⁵ samples, RW dominant from τ ≈ 1 s: the records the issue measured K 0.62× on.
    let (seeds, k_true) = (200u64, 1e-4);
    let (mut inside, mut found, mut ratio) = (0, 0, 0.0);
    for seed in 0..seeds {
        let mut g = Gen::new(30_000 + seed, RATE_HZ);
        let y = sum(&[g.white(100_000, 1e-4), g.random_walk(100_000, k_true)]);
        let t = terms(y);
        if let Some(k) = t.rate_random_walk.as_ref().filter(|k| k.significant) {
            found += 1;
            ratio += k.value / k_true;
            inside += usize::from((k.value - k_true).abs() <= 2.0 * k.u);
        }
    }
    let mean_ratio = ratio / found.max(1) as f64;
    println!(
        "white + RW, {seeds} seeds of 10^5: K significant {found}, within 2u {inside}, mean K/truth {mean_ratio:.4}"
    );
    assert!(
        found + 7 >= seeds as usize,
        "K significant in only {found}/{seeds}"
    );
    assert!(inside >= 180, "K within 2u in only {inside}/{seeds}");
    assert!((mean_ratio - 1.0).abs() < 0.03, "mean K/truth {mean_ratio}");
}

/// A Gauss–Markov process of correlation time `tc_s` and σ `sigma`: its Allan curve rises
/// like a random walk below τ_c and falls like white noise above, which no sum of the five
/// IEEE 952 terms follows.
fn gauss_markov(g: &mut Gen, n: usize, tc_s: f64, sigma: f64) -> Vec<f64> {
    let phi = (-1.0 / (tc_s * g.rate_hz)).exp();
    let drive = g.white(n, sigma * (1.0 - phi * phi).sqrt() / g.rate_hz.sqrt());
    drive
        .iter()
        .scan(0.0, |s, w| {
            *s = phi * *s + w;
            Some(*s)
        })
        .collect()
}

#[test]
fn a_curve_no_sum_of_terms_follows_is_reported_as_not_fitting_with_its_region() {
    let seeds = 20u64;
    let mut rejected = 0;
    for seed in 0..seeds {
        let mut g = Gen::new(40_000 + seed, RATE_HZ);
        let y = sum(&[
            g.white(1 << 16, 2e-5),
            gauss_markov(&mut g, 1 << 16, 2.0, 2e-4),
        ]);
        let t = terms(y);
        let fit = t.fit.as_ref().unwrap();
        if !fit.fits {
            assert!(
                significant(&t).iter().all(|s| !s),
                "seed {seed}: significant on a failed fit"
            );
        }
        if let Some(whole) = whole_rejected(&t).then(|| fit.whole_curve.as_deref().unwrap_or(fit)) {
            rejected += 1;
            assert!(
                !whole.fits && !whole.failing.is_empty(),
                "seed {seed}: no failing region named"
            );
            // The misfit is about the bump, between 0.05 and 50 s.
            assert!(
                whole
                    .failing
                    .iter()
                    .any(|r| r.to_s >= 0.05 && r.from_s <= 50.0),
                "seed {seed}: {:?}",
                whole.failing
            );
        }
    }
    println!("white + Gauss-Markov (τc 2 s), {seeds} seeds of 2^16: fit rejected {rejected}");
    assert!(rejected >= 18, "rejected only {rejected}/{seeds}");
}

#[test]
fn on_a_short_random_walk_record_no_bias_instability_is_found() {
    // 20 s at 1 kHz, white N = 0.53 µV/√Hz and K = 5 µV/√s crossing at 0.18 s: the noise run
    // of `tests/station/noise.rs` (block seed 31's ax), where RW and flicker are hardest to
    // tell apart over two decades.
    let seeds = 200u64;
    let (mut b_alarm, mut k_found, mut rejected) = (0, 0, 0);
    for seed in 0..seeds {
        let mut g = Gen::new(50_000 + seed, 1000.0);
        let y = sum(&[g.white(20_000, 5.3e-7), g.random_walk(20_000, 5e-6)]);
        let t = analyze(y, 1000.0, "V", 0.95, 0).unwrap().terms.unwrap();
        let s = significant(&t);
        b_alarm += usize::from(s[2]);
        k_found += usize::from(s[3]);
        rejected += usize::from(whole_rejected(&t));
    }
    println!(
        "short white + RW, {seeds} seeds of 20 s at 1 kHz: B significant {b_alarm}, K significant {k_found}, fit rejected {rejected}"
    );
    assert!(
        b_alarm <= FALSE_ALARM_OF_200,
        "B significant in {b_alarm}/{seeds} recordings without it"
    );
    assert!(
        rejected <= REJECTED_OF_200,
        "fit rejected in {rejected}/{seeds}"
    );
    assert!(k_found >= 170, "K significant in only {k_found}/{seeds}");
}
