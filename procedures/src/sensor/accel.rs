//! The accelerometer triad's error model, estimated from static positions with gravity as
//! the reference.
//!
//! # Model (method notes §2)
//!
//! The thesis's single-axis model f'ᵢ = (1 + kᵢ)·Aᵢ + εᵢ + χᵢ·Aᵢ·A⊥ᵢ + δf, generalised to
//! the triad with a full 3×3 matrix:
//!
//! f = S·a + b (+ χᵢ·aᵢ·a_⊥(i) in row i)
//!
//! * a: the true specific force in the block frame, m/s²; static: a = −g·gravity_dir_block;
//! * f: the measured (averaged) specific force, m/s²;
//! * S: scale and misalignment, dimensionless; Sᵢᵢ = 1 + kᵢ (scale-factor error kᵢ),
//!   Sᵢⱼ (i ≠ j) ≈ the misalignment / non-orthogonality angle of axis i towards axis j, rad;
//! * b: bias εᵢ, m/s²;
//! * χᵢ: pendulosity (cross-coupling between the input axis and the pendulum's axis
//!   ⊥(i)), s²/m (so χᵢ·aᵢ·a_⊥ is in m/s²; χ in 1/g is χ·g₀);
//! * δf: the fluctuation error, reduced by averaging; its standard uncertainty is the
//!   caller's `u_mean_m_per_s2`.
//!
//! 12 parameters (S, b), 15 with χ. The model is linear in them, so it is fitted per axis by
//! weighted linear least squares (see `lsq`): row i of S, bᵢ and χᵢ from the n observations
//! fᵢ = Sᵢ·a + bᵢ + χᵢ·aᵢ·a_⊥(i). Noise is independent between axes, so the 12×12 (15×15)
//! covariance is block diagonal over the axes.
//!
//! # Parameter order
//!
//! `parameters` and `covariance` use: S_xx, S_xy, S_xz, S_yx, …, S_zz (row-major, 0–8),
//! b_x, b_y, b_z (9–11), then chi_x, chi_y, chi_z (12–14) if estimated.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::lsq::fit_axis;
use super::{AXIS_NAMES, NoiseSource, Parameter, SensorError};
use super::{check_finite, check_uncertainty, check_unit};

const WHAT: &str = "accelerometer position";

/// One static position: the averaged readings and the known gravity direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AccelObservation {
    /// The known gravity direction in the block frame (unit, pointing down).
    pub gravity_dir_block: Vector3<f64>,
    /// The mean measured specific force over the position's samples, m/s².
    pub mean_specific_force_m_per_s2: Vector3<f64>,
    /// Standard uncertainty of that mean per axis, m/s² (σ_sample/√N for white noise).
    pub u_mean_m_per_s2: Vector3<f64>,
}

/// Which accelerometer model to fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AccelModel {
    /// f = S·a + b: 12 parameters, needs ≥ 6 positions spanning ±X, ±Y, ±Z. At tilted
    /// positions an unmodelled χ·A·A⊥ (even in a) leaks into b; at face positions it is
    /// zero.
    Linear,
    /// f = S·a + b + χ·a·a⊥: 15 parameters; needs positions where aᵢ·a_⊥(i) ≠ 0 (tilted
    /// positions, e.g. [`twelve_positions`](super::twelve_positions)).
    WithPendulosity {
        /// ⊥(i): the block axis along which accelerometer i's pendulum lies, the A⊥ of the
        /// thesis's model. Must differ from i. [`AccelModel::PENDULOSITY_CYCLIC`] uses
        /// X→Y, Y→Z, Z→X; set it to the block's actual mounting.
        perpendicular_axis: [usize; 3],
    },
}

impl AccelModel {
    /// The 15-parameter model with A⊥ of X being Y, of Y being Z, of Z being X.
    pub const PENDULOSITY_CYCLIC: AccelModel = AccelModel::WithPendulosity {
        perpendicular_axis: [1, 2, 0],
    };
}

/// Fit configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AccelFitConfig {
    /// Local gravity magnitude, m/s² (e.g. [`Site::gravity_m_per_s2`](super::Site::gravity_m_per_s2)).
    pub gravity_m_per_s2: f64,
    /// The model.
    pub model: AccelModel,
    /// Where σ² comes from (default: the given uncertainties, see [`NoiseSource`]).
    pub noise: NoiseSource,
}

/// The estimated accelerometer errors with their uncertainties.
#[derive(Clone, Debug, PartialEq)]
pub struct AccelEstimate {
    /// S, dimensionless (row i: accelerometer i).
    pub scale_misalignment: Matrix3<f64>,
    /// b, m/s².
    pub bias_m_per_s2: Vector3<f64>,
    /// χ, s²/m, if the model has it.
    pub pendulosity_s2_per_m: Option<Vector3<f64>>,
    /// ⊥(i) used for χ, if the model has it.
    pub perpendicular_axis: Option<[usize; 3]>,
    /// Every parameter with value, unit and standard uncertainty, in the order of the
    /// [module documentation](self).
    pub parameters: Vec<Parameter>,
    /// The full parameter covariance (12×12 or 15×15), same order, in the parameters' units.
    pub covariance: DMatrix<f64>,
    /// Per position: measured − fitted specific force, m/s².
    pub residuals_m_per_s2: Vec<Vector3<f64>>,
    /// Per axis: Σ (residual/u)² over the positions.
    pub chi_squared: Vector3<f64>,
    /// Degrees of freedom per axis, n − p.
    pub degrees_of_freedom: usize,
    /// How the covariance was scaled.
    pub noise: NoiseSource,
}

impl AccelEstimate {
    /// Standard uncertainty of S, per element.
    pub fn u_scale_misalignment(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.parameters[3 * i + j].u)
    }

    /// Standard uncertainty of b, m/s².
    pub fn u_bias_m_per_s2(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.parameters[9 + i].u)
    }

    /// Standard uncertainty of χ, s²/m, if estimated.
    pub fn u_pendulosity_s2_per_m(&self) -> Option<Vector3<f64>> {
        self.pendulosity_s2_per_m
            .map(|_| Vector3::from_fn(|i, _| self.parameters[12 + i].u))
    }

    /// The model's prediction f = S·a + b (+ χ·a·a⊥) for a true specific force a, m/s².
    pub fn predict_m_per_s2(&self, a_m_per_s2: &Vector3<f64>) -> Vector3<f64> {
        let mut f = self.scale_misalignment * a_m_per_s2 + self.bias_m_per_s2;
        if let (Some(chi), Some(perp)) = (self.pendulosity_s2_per_m, self.perpendicular_axis) {
            for i in 0..3 {
                f[i] += chi[i] * a_m_per_s2[i] * a_m_per_s2[perp[i]];
            }
        }
        f
    }

    /// Corrects a measured specific force with the linear part: a = S⁻¹·(f − b), m/s².
    /// (χ is not inverted; it is below the A-30's noise in practice.) `None` if S is
    /// singular.
    pub fn correct_m_per_s2(&self, f_m_per_s2: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.scale_misalignment
            .try_inverse()
            .map(|s_inv| s_inv * (f_m_per_s2 - self.bias_m_per_s2))
    }
}

/// Fits the accelerometer model to static observations.
///
/// Errors: a non-finite or non-positive `gravity_m_per_s2`; a non-finite entry, a gravity
/// direction that is not a unit vector, or a zero uncertainty ([`SensorError::NonFinite`],
/// [`SensorError::InvalidObservation`] naming the position); fewer positions than
/// parameters per axis; positions that do not determine every parameter (e.g. all the
/// same, or χ with face positions only: [`SensorError::Degenerate`] naming the parameter);
/// a bad ⊥ axis.
///
/// ```
/// use nalgebra::Vector3;
/// use strapcal_procedures::sensor::earth::gravity_dir_block;
/// use strapcal_procedures::sensor::*;
/// let g = Site::default().gravity_m_per_s2().unwrap();
/// let bias = Vector3::new(0.01, -0.02, 0.03);
/// let obs: Vec<_> = six_positions().iter().map(|c| {
///     let d = gravity_dir_block(c);
///     AccelObservation {
///         gravity_dir_block: d,
///         mean_specific_force_m_per_s2: -g * d + bias,
///         u_mean_m_per_s2: Vector3::repeat(1e-4),
///     }
/// }).collect();
/// let cfg = AccelFitConfig { gravity_m_per_s2: g, model: AccelModel::Linear, noise: NoiseSource::Given };
/// let est = fit_accelerometers(&obs, &cfg).unwrap();
/// assert!((est.bias_m_per_s2 - bias).norm() < 1e-9);
/// assert!((est.u_bias_m_per_s2().x - 1e-4 / 6f64.sqrt()).abs() < 1e-12);
/// ```
pub fn fit_accelerometers(
    observations: &[AccelObservation],
    config: &AccelFitConfig,
) -> Result<AccelEstimate, SensorError> {
    let g = config.gravity_m_per_s2;
    if !(g.is_finite() && g > 0.0) {
        return Err(SensorError::InvalidArgument {
            field: "gravity_m_per_s2",
            reason: "must be finite and > 0",
        });
    }
    let perp = match config.model {
        AccelModel::Linear => None,
        AccelModel::WithPendulosity { perpendicular_axis } => {
            if perpendicular_axis
                .iter()
                .enumerate()
                .any(|(i, &p)| p > 2 || p == i)
            {
                return Err(SensorError::InvalidArgument {
                    field: "perpendicular_axis",
                    reason: "each entry must be an axis 0..=2 other than its own",
                });
            }
            Some(perpendicular_axis)
        }
    };
    if observations.is_empty() {
        return Err(SensorError::TooFewObservations {
            what: "accelerometer fit",
            got: 0,
            need: 6,
        });
    }
    for (k, o) in observations.iter().enumerate() {
        check_unit(&o.gravity_dir_block, WHAT, k, "gravity direction")?;
        check_finite(
            &o.mean_specific_force_m_per_s2,
            WHAT,
            k,
            "mean specific force",
        )?;
        check_uncertainty(&o.u_mean_m_per_s2, WHAT, k, "uncertainty of the mean")?;
    }
    let n = observations.len();
    let p_axis = if perp.is_some() { 5 } else { 4 };
    let n_params = 3 * p_axis;
    let reference: Vec<Vector3<f64>> = observations
        .iter()
        .map(|o| super::earth::static_specific_force_m_per_s2(&o.gravity_dir_block, g))
        .collect();

    let mut s = Matrix3::zeros();
    let mut bias = Vector3::zeros();
    let mut chi = Vector3::zeros();
    let mut covariance = DMatrix::zeros(n_params, n_params);
    let mut residuals = vec![Vector3::zeros(); n];
    let mut chi_squared = Vector3::zeros();
    let mut dof = 0;
    for i in 0..3 {
        // Columns: a_x, a_y, a_z, 1, (a_i·a_⊥(i)).
        let design = DMatrix::from_fn(n, p_axis, |r, c| match c {
            0..=2 => reference[r][c],
            3 => 1.0,
            _ => perp.map_or(0.0, |p| reference[r][i] * reference[r][p[i]]),
        });
        let y = DVector::from_fn(n, |r, _| observations[r].mean_specific_force_m_per_s2[i]);
        let sigma = DVector::from_fn(n, |r, _| observations[r].u_mean_m_per_s2[i]);
        let names: Vec<String> = (0..p_axis).map(|c| axis_param_name(i, c)).collect();
        let what = ["accelerometer x", "accelerometer y", "accelerometer z"][i];
        let fit = fit_axis(what, &names, &design, &y, &sigma, config.noise)?;
        // Map the axis's columns to the global order.
        let global: Vec<usize> = (0..p_axis)
            .map(|c| match c {
                0..=2 => 3 * i + c,
                3 => 9 + i,
                _ => 12 + i,
            })
            .collect();
        for (a, &ga) in global.iter().enumerate() {
            for (b, &gb) in global.iter().enumerate() {
                covariance[(ga, gb)] = fit.covariance[(a, b)];
            }
        }
        for j in 0..3 {
            s[(i, j)] = fit.params[j];
        }
        bias[i] = fit.params[3];
        if perp.is_some() {
            chi[i] = fit.params[4];
        }
        for (r, res) in residuals.iter_mut().enumerate() {
            res[i] = fit.residuals[r];
        }
        chi_squared[i] = fit.chi_squared;
        dof = fit.dof;
    }
    let mut parameters = Vec::with_capacity(n_params);
    for i in 0..3 {
        for j in 0..3 {
            parameters.push((
                format!("S_{}{}", AXIS_NAMES[i], AXIS_NAMES[j]),
                "1",
                s[(i, j)],
            ));
        }
    }
    for i in 0..3 {
        parameters.push((format!("b_{}", AXIS_NAMES[i]), "m/s²", bias[i]));
    }
    if perp.is_some() {
        for i in 0..3 {
            parameters.push((format!("chi_{}", AXIS_NAMES[i]), "s²/m", chi[i]));
        }
    }
    let parameters = parameters
        .into_iter()
        .enumerate()
        .map(|(k, (name, unit, value))| Parameter {
            name,
            unit,
            value,
            u: covariance[(k, k)].max(0.0).sqrt(),
        })
        .collect();
    Ok(AccelEstimate {
        scale_misalignment: s,
        bias_m_per_s2: bias,
        pendulosity_s2_per_m: perp.map(|_| chi),
        perpendicular_axis: perp,
        parameters,
        covariance,
        residuals_m_per_s2: residuals,
        chi_squared,
        degrees_of_freedom: dof,
        noise: config.noise,
    })
}

fn axis_param_name(i: usize, c: usize) -> String {
    match c {
        0..=2 => format!("S_{}{}", AXIS_NAMES[i], AXIS_NAMES[c]),
        3 => format!("b_{}", AXIS_NAMES[i]),
        _ => format!("chi_{}", AXIS_NAMES[i]),
    }
}
