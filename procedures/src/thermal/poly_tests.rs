//! Behaviour of the thermal fit: Monte Carlo over seeds of a synthetic block (coefficient
//! and held-out coverage, hysteresis, order selection), and the refusals.

use super::*;
use nalgebra::{DMatrix, DVector};
use rand::prelude::*;
use rand_distr::StandardNormal;

/// True coefficients c_k0..c_k3 about T0 = 20 °C: accelerometer bias (m/s²), scale error
/// (1), gyro bias (rad/s), misalignment (rad).
const QUADRATIC: [[f64; 4]; 4] = [
    [0.02, 1e-3, 5e-6, 0.0],
    [1e-4, 2e-6, 3e-8, 0.0],
    [2e-4, 3e-6, -2e-8, 0.0],
    [1e-3, -5e-6, 4e-8, 0.0],
];
/// Per-point standard uncertainties at 20 °C, growing by 30 % towards ±40 °C off.
const SIGMA: [f64; 4] = [2e-4, 5e-6, 3e-7, 2e-5];
/// True hysteresis (heating minus cooling).
const HYSTERESIS: [f64; 4] = [1e-3, 1.5e-5, 8e-7, 0.0];
const U_T_C: f64 = 0.3;
const FIT_C: [f64; 7] = [-40.0, -25.0, -10.0, 5.0, 20.0, 40.0, 60.0];
const HELD_OUT_C: [f64; 3] = [-32.0, 12.0, 50.0];

fn names() -> Vec<ParameterName> {
    [
        ("b_x", "m/s²"),
        ("k_x", "1"),
        ("bg_x", "rad/s"),
        ("m_xy", "rad"),
    ]
    .iter()
    .map(|(n, u)| ParameterName {
        name: n.to_string(),
        unit: u.to_string(),
    })
    .collect()
}

fn config(order: OrderChoice) -> ThermalFitConfig {
    ThermalFitConfig {
        t0_c: 20.0,
        order,
        parameters: names(),
        margin_c: 0.0,
    }
}

fn truth(c: &[[f64; 4]; 4], k: usize, t: f64) -> f64 {
    let d = t - 20.0;
    c[k][0] + c[k][1] * d + c[k][2] * d * d + c[k][3] * d * d * d
}

/// Σ at temperature t: the SIGMA scaled up away from 20 °C, correlations fixed.
fn sigma(t: f64) -> DMatrix<f64> {
    let corr = DMatrix::from_row_slice(
        4,
        4,
        &[
            1.0, 0.6, 0.2, 0.0, 0.6, 1.0, 0.0, 0.0, 0.2, 0.0, 1.0, -0.4, 0.0, 0.0, -0.4, 1.0,
        ],
    );
    let s = 1.0 + 0.3 * ((t - 20.0).abs() / 40.0);
    DMatrix::from_fn(4, 4, |r, c| corr[(r, c)] * SIGMA[r] * SIGMA[c] * s * s)
}

/// A point at true temperature `t_true`: values drawn about the truth with Σ, indexing
/// temperature drawn about t_true with u_T.
fn point(
    rng: &mut StdRng,
    c: &[[f64; 4]; 4],
    t_true: f64,
    leg: Leg,
    held_out: bool,
) -> ThermalPoint {
    let cov = sigma(t_true);
    let l = nalgebra::Cholesky::new(cov.clone()).unwrap().l();
    let e = DVector::from_fn(4, |_, _| rng.sample::<f64, _>(StandardNormal));
    let noise = l * e;
    let et: f64 = rng.sample(StandardNormal);
    ThermalPoint {
        temperature_c: t_true + U_T_C * et,
        u_temperature_c: U_T_C,
        values: (0..4)
            .map(|k| truth(c, k, t_true) + HYSTERESIS[k] * leg.sign() + noise[k])
            .collect(),
        covariance: (0..4)
            .map(|r| (0..4).map(|k| cov[(r, k)]).collect())
            .collect(),
        leg,
        held_out,
    }
}

/// The soak set (7 fitted, 3 held out) or the ramp set (each temperature heating at +0.2 °C
/// and cooling at −0.2 °C, the held-out points soaked).
fn data(rng: &mut StdRng, c: &[[f64; 4]; 4], ramp: bool) -> Vec<ThermalPoint> {
    let mut pts = Vec::new();
    for &t in &FIT_C {
        if ramp {
            pts.push(point(rng, c, t + 0.2, Leg::Heating, false));
            pts.push(point(rng, c, t - 0.2, Leg::Cooling, false));
        } else {
            pts.push(point(rng, c, t, Leg::Soak, false));
        }
    }
    for &t in &HELD_OUT_C {
        pts.push(point(rng, c, t, Leg::Soak, true));
    }
    pts
}

#[derive(Default)]
struct Tally {
    z2_vector: f64,
    seeds: usize,
    z2: f64,
    inside: usize,
    count: usize,
}

impl Tally {
    fn add(&mut self, z: f64) {
        self.z2 += z * z;
        self.inside += usize::from(z.abs() < 1.96);
        self.count += 1;
    }
    fn mean_z2(&self) -> f64 {
        self.z2 / self.count as f64
    }
    fn coverage(&self) -> f64 {
        self.inside as f64 / self.count as f64
    }
    fn check(&self, what: &str) {
        let (m, c) = (self.mean_z2(), self.coverage());
        eprintln!(
            "{what}: mean z² {m:.3}, 95 % coverage {c:.4} over {}",
            self.count
        );
        assert!((0.7..1.4).contains(&m), "{what}: mean z² {m}");
        assert!((0.93..0.97).contains(&c), "{what}: coverage {c}");
    }
}

/// The Monte Carlo of one variant; returns (coefficients, held-out, hysteresis) tallies and
/// the rate of excess-scatter flags.
fn monte_carlo(ramp: bool, seeds: u64) -> (Tally, Tally, Tally, f64) {
    let (mut coef, mut held, mut hyst) = (Tally::default(), Tally::default(), Tally::default());
    let mut flagged = 0;
    for seed in 0..seeds {
        let mut rng = StdRng::seed_from_u64(seed);
        let pts = data(&mut rng, &QUADRATIC, ramp);
        let model = fit_thermal(&pts, &config(OrderChoice::Fixed(2))).unwrap();
        assert_eq!(model.parameters[0].hysteresis.is_some(), ramp);
        flagged += usize::from(model.excess_scatter);
        let mut truth_vec = Vec::new();
        for (k, par) in model.parameters.iter().enumerate() {
            truth_vec.extend_from_slice(&QUADRATIC[k][..3]);
            if let Some(h) = &par.hysteresis {
                // A constant true hysteresis: h_k0 = h, h_k1.. = 0.
                truth_vec.push(HYSTERESIS[k]);
                truth_vec.extend(h.higher.iter().map(|_| 0.0));
            }
        }
        let est: Vec<f64> = model
            .parameters
            .iter()
            .flat_map(|p| {
                let mut v = p.coefficients.clone();
                if let Some(h) = &p.hysteresis {
                    v.push(h.value);
                    v.extend(&h.higher);
                }
                v
            })
            .collect();
        let p = est.len();
        let c = DMatrix::from_fn(p, p, |r, k| model.covariance[r][k]);
        let d = DVector::from_fn(p, |j, _| est[j] - truth_vec[j]);
        let chol = nalgebra::Cholesky::new(c.clone()).unwrap();
        coef.z2_vector += d.dot(&chol.solve(&d)) / p as f64;
        coef.seeds += 1;
        for j in 0..p {
            coef.add(d[j] / c[(j, j)].sqrt());
        }
        for (par, truth) in model.parameters.iter().zip(HYSTERESIS) {
            if let Some(h) = &par.hysteresis
                && truth != 0.0
            {
                hyst.add((h.value - truth) / h.u);
            }
        }
        for r in verify_held_out(&model, &pts).unwrap() {
            r.z.iter().for_each(|&z| held.add(z));
        }
    }
    (coef, held, hyst, flagged as f64 / seeds as f64)
}

#[test]
fn soak_fit_coefficients_and_held_out_residuals_are_honest() {
    let (coef, held, _, flagged) = monte_carlo(false, 250);
    let vector = coef.z2_vector / coef.seeds as f64;
    eprintln!("soak: whole-vector mean z²/p {vector:.3}, excess-scatter rate {flagged:.3}");
    assert!(
        (0.85..1.15).contains(&vector),
        "whole-vector mean z² {vector}"
    );
    coef.check("soak coefficients");
    held.check("soak held-out residuals");
    // The flag is a 99 % test: about 1 % false alarms when the model is right.
    assert!(
        flagged < 0.04,
        "excess scatter flagged in {flagged} of seeds"
    );
}

#[test]
fn ramp_fit_measures_the_hysteresis_with_honest_uncertainty() {
    let (coef, held, hyst, flagged) = monte_carlo(true, 250);
    let vector = coef.z2_vector / coef.seeds as f64;
    eprintln!("ramp: whole-vector mean z²/p {vector:.3}, excess-scatter rate {flagged:.3}");
    assert!(
        (0.85..1.15).contains(&vector),
        "whole-vector mean z² {vector}"
    );
    coef.check("ramp coefficients");
    held.check("ramp held-out residuals");
    hyst.check("ramp hysteresis");
    // And it is resolved: h_x of the accelerometer bias is many u away from zero.
    let mut rng = StdRng::seed_from_u64(99);
    let model = fit_thermal(
        &data(&mut rng, &QUADRATIC, true),
        &config(OrderChoice::Fixed(2)),
    )
    .unwrap();
    let h = model.parameters[0].hysteresis.as_ref().unwrap();
    assert!(h.value / h.u > 4.0, "{h:?}");
    assert_eq!(h.terms(), 2, "a quadratic's hysteresis is linear in T");
}

#[test]
fn a_too_low_order_is_flagged_not_hidden() {
    let mut rng = StdRng::seed_from_u64(5);
    let model = fit_thermal(
        &data(&mut rng, &QUADRATIC, false),
        &config(OrderChoice::Fixed(1)),
    )
    .unwrap();
    assert!(
        model.excess_scatter && model.birge_ratio > 3.0,
        "{}",
        model.birge_ratio
    );
}

/// The fraction of (seed, parameter) pairs whose selected order is `want`.
fn selection_rate(c: &[[f64; 4]; 4], want: usize, criterion: Criterion, seeds: u64) -> f64 {
    let cfg = config(OrderChoice::Select {
        max_order: 3,
        criterion,
    });
    let mut hits = 0;
    for seed in 0..seeds {
        let mut rng = StdRng::seed_from_u64(10_000 + seed);
        let model = fit_thermal(&data(&mut rng, c, false), &cfg).unwrap();
        hits += model.parameters.iter().filter(|p| p.order == want).count();
    }
    hits as f64 / (4 * seeds) as f64
}

#[test]
fn order_selection_finds_a_clear_cubic_and_a_clear_line() {
    let cubic = [
        [0.02, 1e-3, 5e-6, 3e-7],
        [1e-4, 2e-6, 3e-8, 4e-9],
        [2e-4, 3e-6, -2e-8, 1e-9],
        [1e-3, -5e-6, 4e-8, -2e-8],
    ];
    let linear = [
        [0.02, 1e-3, 0.0, 0.0],
        [1e-4, 2e-6, 0.0, 0.0],
        [2e-4, 3e-6, 0.0, 0.0],
        [1e-3, -5e-6, 0.0, 0.0],
    ];
    // Measured (100 seeds × 4 parameters): BIC cubic 1.000, BIC linear 0.830, LOTO cubic
    // 1.000, LOTO linear 0.858; the bounds sit below with room for the seeds' scatter.
    let seeds = 100;
    let rates = [
        (
            "BIC cubic",
            selection_rate(&cubic, 3, Criterion::Bic, seeds),
            0.95,
        ),
        (
            "BIC linear",
            selection_rate(&linear, 1, Criterion::Bic, seeds),
            0.75,
        ),
        (
            "LOTO cubic",
            selection_rate(&cubic, 3, Criterion::LeaveOneTemperatureOut, seeds),
            0.95,
        ),
        (
            "LOTO linear",
            selection_rate(&linear, 1, Criterion::LeaveOneTemperatureOut, seeds),
            0.75,
        ),
    ];
    for (what, rate, bound) in rates {
        eprintln!("order selection {what}: true order in {rate:.3}");
        assert!(rate >= bound, "{what}: {rate} < {bound}");
    }
}

#[test]
fn evaluation_gives_values_slopes_and_refuses_outside_the_range() {
    let mut rng = StdRng::seed_from_u64(1);
    let pts = data(&mut rng, &QUADRATIC, false);
    let model = fit_thermal(&pts, &config(OrderChoice::Fixed(2))).unwrap();
    let e = model.evaluate(20.0).unwrap();
    for (k, c) in QUADRATIC.iter().enumerate() {
        assert!((e.values[k] - c[0]).abs() < 5.0 * e.u[k]);
        assert!((e.slope_per_c[k] - c[1]).abs() < 5.0 * e.u_slope_per_c[k]);
        assert!((e.covariance[k][k].sqrt() - e.u[k]).abs() < 1e-12 * e.u[k].max(1e-300));
    }
    let [lo, hi] = model.range_c;
    assert!(lo < -39.0 && hi > 59.0);
    for t in [hi + 0.5, lo - 0.5, f64::NAN] {
        let err = model.evaluate(t).unwrap_err();
        assert!(
            matches!(err, ProcedureError::OutsideCalibratedRange { .. }),
            "{err}"
        );
    }
    assert!(
        model
            .evaluate(hi + 1.0)
            .unwrap_err()
            .to_string()
            .contains("°C")
    );
    let wider = fit_thermal(
        &pts,
        &ThermalFitConfig {
            margin_c: 2.0,
            ..config(OrderChoice::Fixed(2))
        },
    )
    .unwrap();
    assert!(wider.evaluate(hi + 1.0).is_ok());
    // Serde: versioned, plain, lowercase legs.
    let json = serde_json::to_string(&model).unwrap();
    assert!(json.contains("\"version\":2"));
    let back: ThermalModel = serde_json::from_str(&json).unwrap();
    assert_eq!((back.version, back.parameters.len()), (2, 4));
    // A version-1 model (constant hysteresis, no `higher` keys) still loads and evaluates;
    // one claiming version 1 with a changing hysteresis is refused.
    let mut rng = StdRng::seed_from_u64(8);
    let mut v1 = fit_thermal(
        &data(&mut rng, &QUADRATIC, true),
        &config(OrderChoice::Fixed(1)),
    )
    .unwrap();
    v1.version = 1;
    let v1_json = serde_json::to_string(&v1).unwrap();
    assert!(!v1_json.contains("higher"), "{v1_json}");
    let v1_back: ThermalModel = serde_json::from_str(&v1_json).unwrap();
    assert!(v1_back.evaluate_on(20.0, Leg::Cooling).is_ok());
    let mut ramp2 = fit_thermal(
        &data(&mut rng, &QUADRATIC, true),
        &config(OrderChoice::Fixed(2)),
    )
    .unwrap();
    ramp2.version = 1;
    assert!(
        ramp2
            .evaluate(20.0)
            .unwrap_err()
            .to_string()
            .contains("version")
    );
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * a.abs().max(b.abs());
    assert!(
        back.covariance
            .iter()
            .flatten()
            .zip(model.covariance.iter().flatten())
            .all(|(a, b)| close(*a, *b))
    );
    let (e0, e1) = (model.evaluate(33.0).unwrap(), back.evaluate(33.0).unwrap());
    assert!(e0.values.iter().zip(&e1.values).all(|(a, b)| close(*a, *b)));
    assert_eq!(serde_json::to_string(&Leg::Heating).unwrap(), "\"heating\"");
    // A corrupted stored model is refused, not a panic.
    let mut broken = model.clone();
    broken.parameters[1].order = usize::MAX;
    assert!(broken.evaluate(20.0).is_err());
    let mut broken = model.clone();
    broken.covariance.pop();
    assert!(broken.evaluate(20.0).is_err());
}

#[test]
fn bad_input_names_the_point_and_the_quantity() {
    let mut rng = StdRng::seed_from_u64(2);
    let good = data(&mut rng, &QUADRATIC, false);
    let cfg = config(OrderChoice::Fixed(2));
    let fails = |pts: &[ThermalPoint], cfg: &ThermalFitConfig| {
        fit_thermal(pts, cfg).unwrap_err().to_string()
    };

    let mut pts = good.clone();
    pts[3].values[1] = f64::NAN;
    let msg = fails(&pts, &cfg);
    assert!(
        msg.contains("thermal point #3") && msg.contains("values"),
        "{msg}"
    );

    let mut pts = good.clone();
    pts[4].values.pop();
    let msg = fails(&pts, &cfg);
    assert!(
        msg.contains("#4") && msg.contains("3 values, expected 4"),
        "{msg}"
    );

    let mut pts = good.clone();
    pts[2].covariance[1].pop();
    let msg = fails(&pts, &cfg);
    assert!(
        msg.contains("#2") && msg.contains("covariance") && msg.contains("square"),
        "{msg}"
    );

    let mut pts = good.clone();
    pts[5].covariance[0][1] = 10.0 * pts[5].covariance[0][0];
    pts[5].covariance[1][0] = pts[5].covariance[0][1];
    let msg = fails(&pts, &cfg);
    assert!(
        msg.contains("#5") && msg.contains("positive definite"),
        "{msg}"
    );

    let mut pts = good.clone();
    pts[0].temperature_c = f64::INFINITY;
    assert!(fails(&pts, &cfg).contains("#0: invalid temperature_c"));

    // Four distinct temperatures: enough for order 2, not for 3 (needs 5).
    let few: Vec<_> = good.iter().take(4).cloned().collect();
    assert!(fit_thermal(&few, &cfg).is_ok());
    let err = fit_thermal(&few, &config(OrderChoice::Fixed(3))).unwrap_err();
    assert!(
        matches!(
            err,
            ProcedureError::TooFewTemperatures {
                got: 4,
                need: 5,
                order: 3,
                ..
            }
        ),
        "{err}"
    );
    let select = config(OrderChoice::Select {
        max_order: 3,
        criterion: Criterion::Bic,
    });
    assert!(matches!(
        fit_thermal(&few, &select),
        Err(ProcedureError::TooFewTemperatures { .. })
    ));
    assert!(fit_thermal(&good, &config(OrderChoice::Fixed(4))).is_err());
    let held: Vec<_> = good
        .iter()
        .cloned()
        .map(|p| ThermalPoint {
            held_out: true,
            ..p
        })
        .collect();
    assert!(matches!(
        fit_thermal(&held, &cfg),
        Err(ProcedureError::Empty { .. })
    ));

    // A residual of a bad point names it too.
    let model = fit_thermal(&good, &cfg).unwrap();
    let mut p = good[7].clone();
    p.values.push(0.0);
    let msg = model.residual(&p, 7).unwrap_err().to_string();
    assert!(msg.contains("#7") && msg.contains("values"), "{msg}");
}

/// An error shared by every point (drawn once per seed, 3× the per-point σ): the fit cannot
/// see it; the evaluation is honest only with it given as the shared covariance, and the
/// held-out residuals are honest without it (it cancels). 250 seeds, the usual bands.
#[test]
fn a_shared_error_is_in_the_evaluation_not_in_the_residuals() {
    let shared: Vec<f64> = SIGMA.iter().map(|s| 3.0 * s).collect();
    let shared_cov: Vec<Vec<f64>> = (0..4)
        .map(|r| {
            (0..4)
                .map(|c| if r == c { shared[r] * shared[r] } else { 0.0 })
                .collect()
        })
        .collect();
    let (mut with, mut without, mut held) = (Tally::default(), Tally::default(), Tally::default());
    for seed in 0..250 {
        let mut rng = StdRng::seed_from_u64(10_000 + seed);
        let common: Vec<f64> = shared
            .iter()
            .map(|s| s * rng.sample::<f64, _>(StandardNormal))
            .collect();
        let mut pts = data(&mut rng, &QUADRATIC, false);
        for p in &mut pts {
            for (v, e) in p.values.iter_mut().zip(&common) {
                *v += e;
            }
        }
        let model = fit_thermal(&pts, &config(OrderChoice::Fixed(2))).unwrap();
        for r in verify_held_out(&model, &pts).unwrap() {
            r.z.iter().for_each(|&z| held.add(z));
        }
        let plain = model.evaluate(HELD_OUT_C[1]).unwrap();
        let model = model.with_shared_covariance(shared_cov.clone()).unwrap();
        let full = model.evaluate(HELD_OUT_C[1]).unwrap();
        for k in 0..4 {
            let err = full.values[k] - truth(&QUADRATIC, k, HELD_OUT_C[1]);
            with.add(err / full.u[k]);
            without.add(err / plain.u[k]);
        }
    }
    with.check("evaluation with the shared covariance");
    held.check("held-out residuals (shared error cancels)");
    assert!(
        without.mean_z2() > 3.0,
        "without it the evaluation overclaims: mean z² {}",
        without.mean_z2()
    );
    // A malformed shared covariance is refused.
    let mut rng = StdRng::seed_from_u64(1);
    let model = fit_thermal(
        &data(&mut rng, &QUADRATIC, false),
        &config(OrderChoice::Fixed(2)),
    )
    .unwrap();
    assert!(
        model
            .clone()
            .with_shared_covariance(vec![vec![1.0]])
            .is_err()
    );
    let mut asym = shared_cov.clone();
    asym[0][1] = 1.0;
    assert!(model.with_shared_covariance(asym).is_err());
}

/// A block whose parameters follow its temperature with a play of ±`PLAY_C`: heating they
/// are at T − h_T, cooling at T + h_T, so heating minus cooling is −2h_T·p'(T), linear in T
/// for the quadratic truth (1e-3 m/s² of bias hysteresis change over −40…+60 °C, 5 σ).
const PLAY_C: f64 = 1.0;

/// Fitted at FIT_C on both legs; held out at HELD_OUT_C on both legs.
fn play_data(rng: &mut StdRng) -> Vec<ThermalPoint> {
    let mut pts = Vec::new();
    for (temps, held_out) in [(&FIT_C[..], false), (&HELD_OUT_C[..], true)] {
        for &t in temps {
            for leg in [Leg::Heating, Leg::Cooling] {
                let mut p = point(rng, &QUADRATIC, t, leg, held_out);
                let shift = -2.0 * leg.sign() * PLAY_C;
                for (k, v) in p.values.iter_mut().enumerate() {
                    *v += truth(&QUADRATIC, k, t + shift)
                        - truth(&QUADRATIC, k, t)
                        - HYSTERESIS[k] * leg.sign();
                }
                pts.push(p);
            }
        }
    }
    pts
}

#[test]
fn a_play_hysteresis_that_changes_with_temperature_is_fitted_and_verified_honestly() {
    let (mut held, mut hyst) = (Tally::default(), Tally::default());
    for seed in 0..250 {
        let mut rng = StdRng::seed_from_u64(1_000 + seed);
        let pts = play_data(&mut rng);
        let model = fit_thermal(&pts, &config(OrderChoice::Fixed(2))).unwrap();
        for r in verify_held_out(&model, &pts).unwrap() {
            r.z.iter().for_each(|&z| held.add(z));
        }
        // The leg curves against the truth at a held-out temperature: h_k(T) = −2h_T·p'(T).
        for &t in &HELD_OUT_C {
            let on = model.evaluate_on(t, Leg::Heating).unwrap();
            for k in 0..4 {
                let want = truth(&QUADRATIC, k, t - PLAY_C);
                hyst.add((on.values[k] - want) / on.u[k]);
            }
        }
    }
    held.check("play: held-out residuals on both legs");
    hyst.check("play: the heating curve against the truth at held-out temperatures");
}

/// A held-out point beyond the fitted range (a ramp window at a turn that went further than
/// any fitted one) has no residual rather than failing the verification of the others.
#[test]
fn a_held_out_point_beyond_the_range_is_not_verified_and_the_others_are() {
    let mut rng = StdRng::seed_from_u64(3);
    let mut pts = data(&mut rng, &QUADRATIC, false);
    pts.push(point(&mut rng, &QUADRATIC, 61.0, Leg::Soak, true));
    let model = fit_thermal(&pts, &config(OrderChoice::Fixed(2))).unwrap();
    assert!(!model.covers(61.0) && model.covers(50.0));
    let held = verify_held_out(&model, &pts).unwrap();
    let indexes: Vec<usize> = held.iter().map(|r| r.point_index).collect();
    assert_eq!(
        indexes,
        vec![7, 8, 9],
        "the three held-out points inside the range"
    );
}
