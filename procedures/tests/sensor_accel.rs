//! Statistical honesty of the accelerometer calibration: over many simulated blocks with
//! datasheet-range errors and white noise, every parameter is recovered, the reported
//! uncertainties match the actual errors, the estimator reaches the Cramér–Rao bound, more
//! positions shrink the uncertainty, and bad inputs are errors, not panics.
//!
//! Every simulation is seeded; failure messages name the seeds to replay.

#[allow(dead_code)]
mod sensor_sim;

use nalgebra::{DMatrix, Vector3};
use sensor_sim::{ACCEL_NOISE_M_PER_S2, CrbRatio, TrueAccel, ZStats, crb, rng};
use strapcal_procedures::sensor::earth::gravity_dir_block;
use strapcal_procedures::sensor::{
    AccelFitConfig, AccelModel, NoiseSource, SensorError, SensorModel, Site, accel_measurements,
    fit_accelerometers, six_positions, twelve_positions, twenty_four_positions,
};
use strapcal_procedures::{Limits, Verdict};

fn g() -> f64 {
    Site::default().gravity_m_per_s2().unwrap()
}

fn config(model: AccelModel, noise: NoiseSource) -> AccelFitConfig {
    AccelFitConfig {
        gravity_m_per_s2: g(),
        model,
        noise,
    }
}

/// 2000 blocks, 6 positions, 12-parameter model: z honesty over all 12 parameters and
/// variance/CRB for the bias and scale-factor groups (CRB = σ²(AᵀA)⁻¹ built here from the
/// positions, rows (a_x, a_y, a_z, 1)).
#[test]
fn six_positions_are_honest_and_reach_the_cramer_rao_bound() {
    monte_carlo_linear("6 positions", &six_positions(), 0..2000);
}

/// The same with the 24 cube orientations.
#[test]
fn twenty_four_positions_are_honest_and_reach_the_cramer_rao_bound() {
    monte_carlo_linear("24 positions", &twenty_four_positions(), 10_000..11_000);
}

fn monte_carlo_linear(
    label: &str,
    positions: &[nalgebra::Rotation3<f64>],
    seeds: std::ops::Range<u64>,
) {
    let g = g();
    let cfg = config(AccelModel::Linear, NoiseSource::Given);
    let design = DMatrix::from_fn(positions.len(), 4, |r, c| {
        if c < 3 {
            -g * gravity_dir_block(&positions[r])[c]
        } else {
            1.0
        }
    });
    let bound = crb(&design, ACCEL_NOISE_M_PER_S2);
    let mut z = ZStats::default();
    let (mut bias, mut scale, mut misalignment) = (
        CrbRatio::default(),
        CrbRatio::default(),
        CrbRatio::default(),
    );
    for seed in seeds.clone() {
        let mut r = rng(seed);
        let truth = TrueAccel::draw(&mut r);
        let obs = truth.measure_all(&mut r, positions, g);
        let est = fit_accelerometers(&obs, &cfg).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(est.parameters.len(), 12);
        assert_eq!(est.covariance.shape(), (12, 12));
        let t = truth.params(false);
        for (p, tv) in est.parameters.iter().zip(&t) {
            assert!(
                (p.value - tv).abs() <= 5.0 * p.u,
                "seed {seed}: {} = {} but truth {} (u {})",
                p.name,
                p.value,
                tv,
                p.u
            );
        }
        z.push(seed, &est.parameters, &t);
        for i in 0..3 {
            bias.push(est.bias_m_per_s2[i] - truth.b[i], bound[(3, 3)]);
            for j in 0..3 {
                let err = est.scale_misalignment[(i, j)] - truth.s[(i, j)];
                if i == j {
                    scale.push(err, bound[(j, j)]);
                } else {
                    misalignment.push(err, bound[(j, j)]);
                }
            }
        }
        // The reported covariance is the CRB itself (known σ).
        assert!((est.covariance[(9, 9)] / bound[(3, 3)] - 1.0).abs() < 1e-9);
    }
    z.check(label, seeds.clone());
    bias.check(&format!("{label}, bias b"), seeds.clone());
    scale.check(&format!("{label}, scale S_ii"), seeds.clone());
    misalignment.check(&format!("{label}, misalignment S_ij"), seeds);
}

/// 15-parameter model (χ, ⊥ = X→Y, Y→Z, Z→X) on 6 + 12 = 18 positions: honest, χ
/// recovered.
#[test]
fn pendulosity_model_is_honest_on_eighteen_positions() {
    let g = g();
    let mut positions = six_positions();
    positions.extend(twelve_positions());
    let cfg = config(AccelModel::PENDULOSITY_CYCLIC, NoiseSource::Given);
    let seeds = 20_000..21_000;
    let mut z = ZStats::default();
    let mut chi_z = ZStats::default();
    for seed in seeds.clone() {
        let mut r = rng(seed);
        let truth = TrueAccel::draw(&mut r);
        let obs = truth.measure_all(&mut r, &positions, g);
        let est = fit_accelerometers(&obs, &cfg).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(est.parameters.len(), 15);
        assert_eq!(est.perpendicular_axis, Some([1, 2, 0]));
        z.push(seed, &est.parameters, &truth.params(true));
        chi_z.push(seed, &est.parameters[12..], &truth.params(true)[12..]);
    }
    z.check("18 positions with χ", seeds.clone());
    chi_z.check("18 positions, χ only", seeds);

    // The 12 edge positions alone also determine all 15 parameters.
    let seeds = 22_000..22_500;
    let mut z = ZStats::default();
    for seed in seeds.clone() {
        let mut r = rng(seed);
        let truth = TrueAccel::draw(&mut r);
        let obs = truth.measure_all(&mut r, &twelve_positions(), g);
        let est = fit_accelerometers(&obs, &cfg).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        z.push(seed, &est.parameters, &truth.params(true));
    }
    z.check("12 edge positions with χ", seeds);
}

/// With the noise scale estimated from the residuals (24 positions, 20 dof per axis) the
/// intervals are still honest (E z² = 20/18 for Student-t with 20 dof).
#[test]
fn residual_noise_source_is_honest_with_many_positions() {
    let g = g();
    let positions = twenty_four_positions();
    let cfg = config(AccelModel::Linear, NoiseSource::Residuals);
    let seeds = 30_000..30_500;
    let mut z = ZStats::default();
    for seed in seeds.clone() {
        let mut r = rng(seed);
        let truth = TrueAccel::draw(&mut r);
        let mut obs = truth.measure_all(&mut r, &positions, g);
        // The given u are only weights here: make them wrong by a factor of 7.
        for o in &mut obs {
            o.u_mean_m_per_s2 *= 7.0;
        }
        let est = fit_accelerometers(&obs, &cfg).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(est.degrees_of_freedom, 20);
        z.push(seed, &est.parameters, &truth.params(false));
    }
    z.check("24 positions, σ from residuals", seeds);
}

#[test]
fn more_positions_shrink_the_uncertainty() {
    let g = g();
    let cfg = config(AccelModel::Linear, NoiseSource::Given);
    let mut r = rng(7);
    let truth = TrueAccel::draw(&mut r);
    let six = fit_accelerometers(&truth.measure_all(&mut r, &six_positions(), g), &cfg).unwrap();
    let many = fit_accelerometers(
        &truth.measure_all(&mut r, &twenty_four_positions(), g),
        &cfg,
    )
    .unwrap();
    for (a, b) in six.parameters.iter().zip(&many.parameters) {
        assert!(
            b.u < a.u,
            "{}: u(24) = {} not below u(6) = {}",
            a.name,
            b.u,
            a.u
        );
        // 24 = the 6 gravity directions 4 times: u shrinks by exactly 2.
        assert!(
            (a.u / b.u - 2.0).abs() < 1e-9,
            "{}: ratio {}",
            a.name,
            a.u / b.u
        );
    }
    println!(
        "u(b_x): 6 positions {:.3e} m/s², 24 positions {:.3e} m/s²",
        six.u_bias_m_per_s2().x,
        many.u_bias_m_per_s2().x
    );
}

#[test]
fn residuals_are_reported_per_position() {
    let g = g();
    let cfg = config(AccelModel::Linear, NoiseSource::Given);
    let mut r = rng(11);
    let truth = TrueAccel::draw(&mut r);
    let mut obs = truth.measure_all(&mut r, &twenty_four_positions(), g);
    obs[5].mean_specific_force_m_per_s2.y += 100.0 * ACCEL_NOISE_M_PER_S2;
    let est = fit_accelerometers(&obs, &cfg).unwrap();
    assert_eq!(est.residuals_m_per_s2.len(), 24);
    let worst = (0..24)
        .max_by(|&a, &b| {
            est.residuals_m_per_s2[a]
                .y
                .abs()
                .total_cmp(&est.residuals_m_per_s2[b].y.abs())
        })
        .unwrap();
    assert_eq!(worst, 5, "the disturbed position has the largest residual");
    assert!(est.chi_squared.y > 1000.0 && est.chi_squared.x < 60.0);
}

#[test]
fn degenerate_positions_are_clear_errors() {
    let g = g();
    let mut r = rng(3);
    let truth = TrueAccel::draw(&mut r);
    let c = six_positions()[0];
    let same: Vec<_> = (0..24)
        .map(|_| truth.measure(&mut r, &gravity_dir_block(&c), g))
        .collect();
    let err =
        fit_accelerometers(&same, &config(AccelModel::Linear, NoiseSource::Given)).unwrap_err();
    assert!(matches!(err, SensorError::Degenerate { .. }), "{err}");
    println!("all positions the same: {err}");

    // χ cannot be seen at the face positions (aᵢ·a_⊥ = 0 everywhere).
    let faces = truth.measure_all(&mut r, &twenty_four_positions(), g);
    let err = fit_accelerometers(
        &faces,
        &config(AccelModel::PENDULOSITY_CYCLIC, NoiseSource::Given),
    )
    .unwrap_err();
    assert!(err.to_string().contains("chi_x"), "{err}");
    println!("χ with faces only: {err}");

    let five = &truth.measure_all(&mut r, &six_positions(), g)[..3];
    let err =
        fit_accelerometers(five, &config(AccelModel::Linear, NoiseSource::Given)).unwrap_err();
    assert!(
        matches!(
            err,
            SensorError::TooFewObservations {
                got: 3,
                need: 4,
                ..
            }
        ),
        "{err}"
    );
    let six = truth.measure_all(&mut r, &six_positions(), g);
    assert!(fit_accelerometers(&[], &config(AccelModel::Linear, NoiseSource::Given)).is_err());
    let bad_perp = AccelModel::WithPendulosity {
        perpendicular_axis: [0, 2, 0],
    };
    assert!(matches!(
        fit_accelerometers(&six, &config(bad_perp, NoiseSource::Given)),
        Err(SensorError::InvalidArgument { .. })
    ));
}

#[test]
fn non_finite_and_invalid_inputs_are_errors() {
    let g = g();
    let mut r = rng(5);
    let truth = TrueAccel::draw(&mut r);
    let good = truth.measure_all(&mut r, &six_positions(), g);
    let cfg = config(AccelModel::Linear, NoiseSource::Given);
    let mut bad = good.clone();
    bad[4].mean_specific_force_m_per_s2.z = f64::NAN;
    let err = fit_accelerometers(&bad, &cfg).unwrap_err();
    assert_eq!(
        err,
        SensorError::NonFinite {
            what: "accelerometer position",
            index: 4,
            quantity: "mean specific force"
        }
    );
    assert_eq!(
        err.to_string(),
        "accelerometer position #4: non-finite mean specific force"
    );
    let mut bad = good.clone();
    bad[1].u_mean_m_per_s2.x = f64::INFINITY;
    assert!(matches!(
        fit_accelerometers(&bad, &cfg),
        Err(SensorError::NonFinite { index: 1, .. })
    ));
    let mut bad = good.clone();
    bad[2].u_mean_m_per_s2.x = 0.0;
    assert!(matches!(
        fit_accelerometers(&bad, &cfg),
        Err(SensorError::InvalidObservation { index: 2, .. })
    ));
    let mut bad = good.clone();
    bad[3].gravity_dir_block = Vector3::new(1.0, 1.0, 0.0);
    assert!(matches!(
        fit_accelerometers(&bad, &cfg),
        Err(SensorError::InvalidObservation { index: 3, .. })
    ));
    let mut bad_g = cfg;
    bad_g.gravity_m_per_s2 = f64::NAN;
    assert!(matches!(
        fit_accelerometers(&good, &bad_g),
        Err(SensorError::InvalidArgument { .. })
    ));
}

#[test]
fn estimates_become_guard_banded_measurements() {
    let g = g();
    let model = SensorModel::default();
    let mut r = rng(13);
    let mut truth = TrueAccel::draw(&mut r);
    truth.b.x = 5e-3 * sensor_sim_g0();
    truth.b.y = 12e-3 * sensor_sim_g0(); // outside ±10 mg
    let est = fit_accelerometers(
        &truth.measure_all(&mut r, &twenty_four_positions(), g),
        &config(AccelModel::Linear, NoiseSource::Given),
    )
    .unwrap();
    let ms = accel_measurements(&est, &model);
    assert_eq!(ms.len(), 3 * 4);
    let by_name = |n: &str| {
        ms.iter()
            .find(|m| m.name == n)
            .unwrap_or_else(|| panic!("{n}"))
    };
    let bx = by_name("accel_x_bias");
    assert_eq!(bx.unit, "mg");
    assert!((bx.value - 5.0).abs() < 0.01);
    assert_eq!(bx.limits, Some(Limits::symmetric(10.0)));
    assert_eq!(bx.verdict, Some(Verdict::Pass));
    assert_eq!(by_name("accel_y_bias").verdict, Some(Verdict::Fail));
    assert_eq!(by_name("accel_z_scale_error").unit, "ppm");
    assert_eq!(by_name("accel_xy_misalignment").unit, "mrad");
    // The model is configurable through serde.
    let json = serde_json::to_string(&model).unwrap();
    let back: SensorModel = serde_json::from_str(&json).unwrap();
    assert_eq!(back, model);
}

fn sensor_sim_g0() -> f64 {
    strapcal_procedures::sensor::STANDARD_GRAVITY_M_PER_S2
}
