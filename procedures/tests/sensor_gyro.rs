//! Statistical honesty of the gyro calibration: over many simulated blocks with DNG-15
//! datasheet-range errors and white noise, every parameter (bias, scale/misalignment,
//! g-sensitivity) is recovered with honest uncertainties at the Cramér–Rao bound, the Earth
//! rate at 55° N is removed (a fit that ignores it is visibly biased), and bad inputs are
//! errors, not panics.
//!
//! Every simulation is seeded; failure messages name the seeds to replay.

#[allow(dead_code)]
mod sensor_sim;

use nalgebra::{DMatrix, DVector, Rotation3, Vector3};
use sensor_sim::{
    CrbRatio, GYRO_NOISE_RAD_PER_S, RAD_PER_S_PER_DEG_PER_H, TrueGyro, ZStats, crb, rng,
};
use strapcal_procedures::sensor::earth::gravity_dir_block;
use strapcal_procedures::sensor::{
    EARTH_RATE_RAD_PER_S, GSensitivityModel, GyroFitConfig, GyroRateObservation,
    GyroStaticObservation, NoiseSource, RateSegment, SensorError, SensorModel, Site, fit_gyros,
    gyro_measurements, rate_table_segments, six_positions, twenty_four_positions,
};

const SITE: Site = Site::CHELYABINSK;

fn config(g_sensitivity: GSensitivityModel) -> GyroFitConfig {
    GyroFitConfig {
        site: SITE,
        g_sensitivity,
        noise: NoiseSource::Given,
    }
}

/// ±10, ±30, ±50 °/s about each axis (within the DNG-15's 60 °/s continuous range).
fn segments() -> Vec<RateSegment> {
    rate_table_segments(&[10f64.to_radians(), 30f64.to_radians(), 50f64.to_radians()])
}

struct Run {
    statics: Vec<GyroStaticObservation>,
    rates: Vec<GyroRateObservation>,
}

fn simulate(
    seed: u64,
    positions: &[Rotation3<f64>],
    segs: &[RateSegment],
    full_g: bool,
) -> (TrueGyro, Run) {
    let mut r = rng(seed);
    let truth = TrueGyro::draw(&mut r, full_g);
    let statics = positions
        .iter()
        .map(|c| truth.measure_static(&mut r, &SITE, c))
        .collect();
    let rates = segs
        .iter()
        .map(|s| truth.measure_rate(&mut r, &SITE, s))
        .collect();
    (truth, Run { statics, rates })
}

/// The test's own design matrix for one axis: rows (ω_x, ω_y, ω_z, 1, a_x, a_y, a_z) with
/// the true rates, or with the Earth rate left out when `ignore_earth_rate`.
fn design(
    positions: &[Rotation3<f64>],
    segs: &[RateSegment],
    ignore_earth_rate: bool,
) -> DMatrix<f64> {
    let g = SITE.gravity_m_per_s2().unwrap();
    let phi = SITE.latitude_deg.to_radians();
    let omega_ned = Vector3::new(
        EARTH_RATE_RAD_PER_S * phi.cos(),
        0.0,
        -EARTH_RATE_RAD_PER_S * phi.sin(),
    );
    let mut rows: Vec<[f64; 7]> = Vec::new();
    for c in positions {
        let w = if ignore_earth_rate {
            Vector3::zeros()
        } else {
            c * omega_ned
        };
        let a = -g * gravity_dir_block(c);
        rows.push([w.x, w.y, w.z, 1.0, a.x, a.y, a.z]);
    }
    for s in segs {
        let up = -s.gravity_dir_block;
        let w = if ignore_earth_rate {
            s.table_rate_block_rad_per_s
        } else {
            s.table_rate_block_rad_per_s + EARTH_RATE_RAD_PER_S * phi.sin() * up
        };
        let a = g * up;
        rows.push([w.x, w.y, w.z, 1.0, a.x, a.y, a.z]);
    }
    DMatrix::from_fn(rows.len(), 7, |r, c| rows[r][c])
}

fn monte_carlo_full(label: &str, positions: &[Rotation3<f64>], seeds: std::ops::Range<u64>) {
    let segs = segments();
    let bound = crb(&design(positions, &segs, false), GYRO_NOISE_RAD_PER_S);
    let cfg = config(GSensitivityModel::Full);
    let mut z = ZStats::default();
    let mut g_z = ZStats::default();
    let (mut bias, mut scale, mut misalignment, mut g_sens) = (
        CrbRatio::default(),
        CrbRatio::default(),
        CrbRatio::default(),
        CrbRatio::default(),
    );
    for seed in seeds.clone() {
        let (truth, run) = simulate(seed, positions, &segs, true);
        let est = fit_gyros(&run.statics, &run.rates, &cfg)
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(est.parameters.len(), 21);
        assert_eq!(est.covariance.shape(), (21, 21));
        let t = truth.params(true);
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
        g_z.push(seed, &est.parameters[12..], &t[12..]);
        for i in 0..3 {
            bias.push(est.bias_rad_per_s[i] - truth.b[i], bound[(3, 3)]);
            for j in 0..3 {
                let err = est.scale_misalignment[(i, j)] - truth.m[(i, j)];
                if i == j {
                    scale.push(err, bound[(j, j)]);
                } else {
                    misalignment.push(err, bound[(j, j)]);
                }
                let err = est.g_sensitivity_rad_per_s_per_m_per_s2[(i, j)] - truth.g_sens[(i, j)];
                g_sens.push(err, bound[(4 + j, 4 + j)]);
            }
        }
    }
    z.check(label, seeds.clone());
    g_z.check(&format!("{label}, G only"), seeds.clone());
    bias.check(&format!("{label}, bias b"), seeds.clone());
    scale.check(&format!("{label}, scale M_ii"), seeds.clone());
    misalignment.check(&format!("{label}, misalignment M_ij"), seeds.clone());
    g_sens.check(&format!("{label}, g-sensitivity G"), seeds);
}

/// 1000 blocks, 6 static positions + 18 rate segments, full G (21 parameters).
#[test]
fn six_static_positions_and_rate_table_are_honest_at_the_cramer_rao_bound() {
    monte_carlo_full("gyro, 6 static + 18 rate", &six_positions(), 0..1000);
}

/// 500 blocks, 24 static positions + 18 rate segments, full G.
#[test]
fn twenty_four_static_positions_are_honest_at_the_cramer_rao_bound() {
    monte_carlo_full(
        "gyro, 24 static + 18 rate",
        &twenty_four_positions(),
        5000..5500,
    );
}

/// Per-axis G (15 parameters) on a block whose G is diagonal.
#[test]
fn per_axis_g_sensitivity_is_recovered() {
    let segs = segments();
    let cfg = config(GSensitivityModel::PerAxis);
    let seeds = 9000..9400;
    let mut z = ZStats::default();
    for seed in seeds.clone() {
        let (truth, run) = simulate(seed, &six_positions(), &segs, false);
        let est = fit_gyros(&run.statics, &run.rates, &cfg)
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(est.parameters.len(), 15);
        assert_eq!(est.parameters[12].name, "G_xx");
        z.push(seed, &est.parameters, &truth.params(false));
        let gs = est.g_sensitivity_rad_per_s_per_m_per_s2;
        assert!((0..3).all(|i| (0..3).all(|j| i == j || gs[(i, j)] == 0.0)));
    }
    z.check("gyro per-axis G", seeds);
}

/// Least squares with equal weights, independent of the crate.
fn plain_lsq(a: &DMatrix<f64>, y: &DVector<f64>) -> DVector<f64> {
    let ata = a.transpose() * a;
    ata.try_inverse().expect("full rank") * (a.transpose() * y)
}

/// A fit that ignores the Earth rate (static ω = 0, rate segments ω = table rate) is biased
/// by the Earth rate's projection, several °/h at 55° N; the crate's fit is not.
#[test]
fn ignoring_the_earth_rate_biases_the_gyro_bias_and_ours_does_not() {
    let positions = six_positions();
    let segs = segments();
    let a_ignore = design(&positions, &segs, true);
    let a_true = design(&positions, &segs, false);
    let cfg = config(GSensitivityModel::Full);
    let seeds = 40_000..40_500;
    let n = seeds.clone().count() as f64;
    let mut ours_z = ZStats::default();
    let mut u_b_max = 0.0f64;
    let mut ours_mean_err = Vector3::<f64>::zeros();
    let mut naive_mean_err = Vector3::<f64>::zeros();
    let mut naive_g_mean_err = Vector3::<f64>::zeros();
    for seed in seeds.clone() {
        let (truth, run) = simulate(seed, &positions, &segs, true);
        let est = fit_gyros(&run.statics, &run.rates, &cfg).unwrap();
        ours_z.push(seed, &est.parameters[9..12], &truth.params(true)[9..12]);
        ours_mean_err += (est.bias_rad_per_s - truth.b) / n;
        u_b_max = u_b_max.max(est.u_bias_rad_per_s().max());
        for i in 0..3 {
            let y = DVector::from_iterator(
                run.statics.len() + run.rates.len(),
                run.statics
                    .iter()
                    .map(|o| o.mean_rate_rad_per_s[i])
                    .chain(run.rates.iter().map(|o| o.mean_rate_rad_per_s[i])),
            );
            let x = plain_lsq(&a_ignore, &y);
            naive_mean_err[i] += (x[3] - truth.b[i]) / n;
            naive_g_mean_err[i] += (x[4 + i] - truth.g_sens[(i, i)]) / n;
            // Sanity: the same plain LSQ with the true design gives the crate's answer.
            let x_true = plain_lsq(&a_true, &y);
            assert!((x_true[3] - est.bias_rad_per_s[i]).abs() < 1e-3 * est.u_bias_rad_per_s()[i]);
        }
    }
    let to_dph = 1.0 / RAD_PER_S_PER_DEG_PER_H;
    let to_dphg = to_dph * strapcal_procedures::sensor::STANDARD_GRAVITY_M_PER_S2;
    let phi = SITE.latitude_deg.to_radians();
    // Predicted shift of the ignoring fit for M = I (E[M] = I over the seeds): the omitted
    // regressor difference D = A_true − A_ignore (only the ω columns) projected by its LSQ:
    // Δx = (AᵀA)⁻¹Aᵀ·D·e_i.
    let d = &a_true - &a_ignore;
    let proj = (a_ignore.transpose() * &a_ignore).try_inverse().unwrap() * a_ignore.transpose();
    let predicted = |i: usize| &proj * d.column(i);
    println!(
        "Earth rate at 55°: U cos φ = {:.2} °/h, U sin φ = {:.2} °/h, U sin φ / g = {:.2} (°/h)/g",
        EARTH_RATE_RAD_PER_S * phi.cos() * to_dph,
        EARTH_RATE_RAD_PER_S * phi.sin() * to_dph,
        EARTH_RATE_RAD_PER_S * phi.sin() * to_dphg / SITE.gravity_m_per_s2().unwrap()
    );
    let u_b_mean = GYRO_NOISE_RAD_PER_S; // generous bound on u(b) (it is ≈ 0.4 σ here)
    for i in 0..3 {
        let p = predicted(i);
        println!(
            "axis {i}: Earth rate ignored: mean b error {:+.3} °/h (predicted {:+.3}), mean G_ii error {:+.3} (°/h)/g (predicted {:+.3}); ours: mean b error {:+.4} °/h",
            naive_mean_err[i] * to_dph,
            p[3] * to_dph,
            naive_g_mean_err[i] * to_dphg,
            p[4 + i] * to_dphg,
            ours_mean_err[i] * to_dph,
        );
        assert!((naive_mean_err[i] - p[3]).abs() < 0.05 * p[3].abs() + 5.0 * u_b_mean / n.sqrt());
        // The ignored vertical Earth rate is absorbed as a g-sensitivity of ≈ U sin φ / g
        // (12.3 (°/h)/g, 2.5 times the DNG-15 limit).
        assert!(naive_g_mean_err[i] * to_dphg > 8.0, "axis {i}");
        // Ours is unbiased to within 4 standard errors of the mean.
        assert!(
            ours_mean_err[i].abs() < 4.0 * u_b_mean / n.sqrt(),
            "axis {i}"
        );
    }
    // The ignored horizontal Earth rate lands in the bias: several °/h, ≫ u(b).
    assert!(naive_mean_err.amax() * to_dph > 1.0);
    assert!(
        naive_mean_err.amax() > 100.0 * u_b_max,
        "ignoring-fit bias {} rad/s vs u(b) ≤ {u_b_max}",
        naive_mean_err.amax()
    );
    println!("largest u(b) of our fit: {:.4} °/h", u_b_max * to_dph);
    ours_z.check("gyro bias, Earth rate removed", seeds);
}

#[test]
fn more_static_positions_shrink_the_bias_uncertainty() {
    let segs = segments();
    let cfg = config(GSensitivityModel::Full);
    let (_, six) = simulate(1, &six_positions(), &segs, true);
    let (_, many) = simulate(1, &twenty_four_positions(), &segs, true);
    let a = fit_gyros(&six.statics, &six.rates, &cfg).unwrap();
    let b = fit_gyros(&many.statics, &many.rates, &cfg).unwrap();
    let to_dph = 1.0 / RAD_PER_S_PER_DEG_PER_H;
    for i in 0..3 {
        assert!(b.u_bias_rad_per_s()[i] < a.u_bias_rad_per_s()[i]);
        for j in 0..3 {
            let (ua, ub) = (
                a.u_g_sensitivity_rad_per_s_per_m_per_s2()[(i, j)],
                b.u_g_sensitivity_rad_per_s_per_m_per_s2()[(i, j)],
            );
            assert!(ub < ua, "G_{i}{j}: {ub} not below {ua}");
        }
    }
    println!(
        "u(b_x): 6 static {:.4} °/h, 24 static {:.4} °/h",
        a.u_bias_rad_per_s().x * to_dph,
        b.u_bias_rad_per_s().x * to_dph
    );
    assert_eq!(a.static_residuals_rad_per_s.len(), 6);
    assert_eq!(b.static_residuals_rad_per_s.len(), 24);
    assert_eq!(b.rate_residuals_rad_per_s.len(), 18);
}

#[test]
fn degenerate_observations_are_clear_errors() {
    let segs = segments();
    let cfg = config(GSensitivityModel::Full);
    let (_, run) = simulate(2, &six_positions(), &segs, true);
    // Six static positions alone: 6 observations for 7 parameters per axis.
    let err = fit_gyros(&run.statics, &[], &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            SensorError::TooFewObservations {
                got: 6,
                need: 7,
                ..
            }
        ),
        "{err}"
    );
    // The six positions four times over (same heading): M is only seen through the Earth
    // rate, whose vertical part is collinear with a and whose north part takes only six
    // values, so M and G cannot be told apart.
    let repeated: Vec<_> = (0..4).flat_map(|_| run.statics.iter().copied()).collect();
    let err = fit_gyros(&repeated, &[], &cfg).unwrap_err();
    assert!(matches!(err, SensorError::Degenerate { .. }), "{err}");
    println!("6 static positions ×4, no rate table: {err}");
    // The 24 cube orientations alone are not degenerate: the Earth rate at four headings
    // determines M, but only to ≈ 0.2 % (the rate table does far better).
    let (_, run24) = simulate(2, &twenty_four_positions(), &segs, true);
    let earth_only = fit_gyros(&run24.statics, &[], &cfg).unwrap();
    let with_table = fit_gyros(&run24.statics, &run24.rates, &cfg).unwrap();
    let (u_earth, u_table) = (
        earth_only.u_scale_misalignment()[(0, 0)],
        with_table.u_scale_misalignment()[(0, 0)],
    );
    println!("u(M_xx): 24 static only {u_earth:.2e}, with the rate table {u_table:.2e}");
    assert!(u_earth > 100.0 * u_table);
    // Everything in one position.
    let same_static = vec![run.statics[0]; 12];
    let same_rate = vec![run.rates[0]; 12];
    let err = fit_gyros(&same_static, &same_rate, &cfg).unwrap_err();
    assert!(matches!(err, SensorError::Degenerate { .. }), "{err}");
    println!("all positions the same: {err}");
    // No input at all.
    assert!(fit_gyros(&[], &[], &cfg).is_err());
}

#[test]
fn non_finite_and_invalid_inputs_are_errors() {
    let segs = segments();
    let cfg = config(GSensitivityModel::Full);
    let (_, run) = simulate(4, &six_positions(), &segs, true);
    let mut statics = run.statics.clone();
    statics[2].mean_rate_rad_per_s.y = f64::NAN;
    let err = fit_gyros(&statics, &run.rates, &cfg).unwrap_err();
    assert_eq!(
        err.to_string(),
        "gyro static position #2: non-finite mean rate"
    );
    let mut rates = run.rates.clone();
    rates[7].table_rate_block_rad_per_s.x = f64::INFINITY;
    let err = fit_gyros(&run.statics, &rates, &cfg).unwrap_err();
    assert_eq!(
        err.to_string(),
        "gyro rate segment #7: non-finite table rate"
    );
    let mut rates = run.rates.clone();
    rates[3].u_mean_rad_per_s.z = -1.0;
    assert!(matches!(
        fit_gyros(&run.statics, &rates, &cfg),
        Err(SensorError::InvalidObservation { index: 3, .. })
    ));
    let mut rates = run.rates.clone();
    rates[0].gravity_dir_block = Vector3::zeros();
    assert!(matches!(
        fit_gyros(&run.statics, &rates, &cfg),
        Err(SensorError::InvalidObservation { index: 0, .. })
    ));
    let mut rates = run.rates.clone();
    rates[1].table_rate_block_rad_per_s = Vector3::new(0.1, 0.1, 0.0);
    let err = fit_gyros(&run.statics, &rates, &cfg).unwrap_err();
    assert!(err.to_string().contains("vertical"), "{err}");
    let mut bad_site = cfg;
    bad_site.site.latitude_deg = f64::NAN;
    assert!(matches!(
        fit_gyros(&run.statics, &run.rates, &bad_site),
        Err(SensorError::InvalidArgument { .. })
    ));
}

#[test]
fn estimates_become_guard_banded_measurements() {
    let segs = segments();
    let (mut truth, _) = simulate(6, &six_positions(), &segs, true);
    truth.b = Vector3::new(20.0, -50.0, 44.99) * RAD_PER_S_PER_DEG_PER_H;
    let mut r = rng(6);
    let statics: Vec<_> = six_positions()
        .iter()
        .map(|c| truth.measure_static(&mut r, &SITE, c))
        .collect();
    let rates: Vec<_> = segs
        .iter()
        .map(|s| truth.measure_rate(&mut r, &SITE, s))
        .collect();
    let est = fit_gyros(&statics, &rates, &config(GSensitivityModel::Full)).unwrap();
    let ms = gyro_measurements(&est, &SensorModel::default());
    assert_eq!(ms.len(), 3 * (1 + 1 + 2 + 3));
    let by_name = |n: &str| {
        ms.iter()
            .find(|m| m.name == n)
            .unwrap_or_else(|| panic!("{n}"))
    };
    use strapcal_procedures::Verdict;
    let bx = by_name("gyro_x_bias");
    assert_eq!(bx.unit, "°/h");
    assert!((bx.value - 20.0).abs() < 0.2);
    assert_eq!(bx.verdict, Some(Verdict::Pass));
    assert_eq!(by_name("gyro_y_bias").verdict, Some(Verdict::Fail));
    assert_eq!(by_name("gyro_z_bias").verdict, Some(Verdict::Marginal));
    let scale = by_name("gyro_x_scale_error");
    assert_eq!(scale.unit, "%");
    assert!((scale.limits.unwrap().upper - 7.246).abs() < 1e-3);
    assert_eq!(by_name("gyro_xz_g_sensitivity").unit, "(°/h)/g");
}
