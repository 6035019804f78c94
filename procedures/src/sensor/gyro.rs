//! The gyro triad's error model: bias, scale/misalignment and g-sensitivity, estimated
//! jointly from static positions (Earth rate removed) and rate-table segments.
//!
//! # Model (method notes §2: additive drift, multiplicative error, acceleration-
//! proportional drift)
//!
//! ω_meas = M·ω + b + G·a
//!
//! * ω: the true angular rate of the block in inertial space, block frame, rad/s;
//! * a: the true specific force, block frame, m/s²;
//! * M: scale and misalignment, dimensionless; Mᵢᵢ = 1 + kᵢ (the DNG-15's 690 ± 50
//!   (°/h)/mA leaves |kᵢ| ≤ 7.25 % after the nominal scale), Mᵢⱼ ≈ misalignment angle, rad;
//! * b: drift independent of acceleration, rad/s;
//! * G: g-sensitive drift, (rad/s)/(m/s²): full 3×3 or per axis (diagonal).
//!
//! # What the fit takes as ω and a
//!
//! * Static position with orientation C_b←n: ω = C_b←n·Ω_n, Ω_n = (U cos φ, 0, −U sin φ)
//!   (the Earth rate, removed, not ignored: at 55° it is 8.6 °/h north and 12.3 °/h up),
//!   a = −g·C_b←n·(0, 0, 1).
//! * Rate segment (table axis vertical, whole revolutions): ω = ω_table + U·sin φ·up, where
//!   up = −gravity_dir_block (the horizontal Earth rate averages to zero over whole
//!   revolutions, the vertical component does not), a = −g·gravity_dir_block.
//!
//! The model is linear in (M, b, G), fitted per gyro axis by weighted least squares over
//! all static and rate observations together, so the bias estimate is corrected for M·Ω
//! and G·a, and the covariance includes their correlations. The static positions determine
//! b and G; the rate segments determine M.
//!
//! # Parameter order
//!
//! `parameters` and `covariance`: M_xx … M_zz (row-major, 0–8), b_x, b_y, b_z (9–11), then
//! G row-major G_xx … G_zz (12–20, full) or G_xx, G_yy, G_zz (12–14, per axis).

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};

use super::lsq::fit_axis;
use super::{AXIS_NAMES, NoiseSource, Parameter, SensorError, Site};
use super::{check_finite, check_uncertainty, check_unit};

/// One observation as the fit sees it: (true rate ω, true specific force a, measured rate,
/// its uncertainty), block frame, SI units.
type Row = (Vector3<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>);

/// One static position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GyroStaticObservation {
    /// The block's orientation C_b←n (known from the fixture).
    pub c_block_from_ned: Rotation3<f64>,
    /// The mean measured rate, block frame, rad/s.
    pub mean_rate_rad_per_s: Vector3<f64>,
    /// Standard uncertainty of that mean per axis, rad/s.
    pub u_mean_rad_per_s: Vector3<f64>,
}

/// One rate-table segment (see [`RateSegment`](super::RateSegment)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GyroRateObservation {
    /// The table rate relative to the Earth, block frame, rad/s (about a vertical axis).
    pub table_rate_block_rad_per_s: Vector3<f64>,
    /// The gravity direction in the block frame (unit).
    pub gravity_dir_block: Vector3<f64>,
    /// The mean measured rate over whole revolutions, block frame, rad/s.
    pub mean_rate_rad_per_s: Vector3<f64>,
    /// Standard uncertainty of that mean per axis, rad/s.
    pub u_mean_rad_per_s: Vector3<f64>,
}

/// How much of G to estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GSensitivityModel {
    /// Full 3×3 G (drift of axis i proportional to every component of a): 21 parameters.
    #[default]
    Full,
    /// Diagonal G (drift of axis i proportional to aᵢ): 15 parameters.
    PerAxis,
}

/// Fit configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GyroFitConfig {
    /// The station site (latitude for the Earth rate, latitude and height for g).
    pub site: Site,
    /// Full or per-axis g-sensitivity.
    pub g_sensitivity: GSensitivityModel,
    /// Where σ² comes from (default: the given uncertainties, see [`NoiseSource`]).
    pub noise: NoiseSource,
}

/// The estimated gyro errors with their uncertainties.
#[derive(Clone, Debug, PartialEq)]
pub struct GyroEstimate {
    /// M, dimensionless (row i: gyro i).
    pub scale_misalignment: Matrix3<f64>,
    /// b, rad/s.
    pub bias_rad_per_s: Vector3<f64>,
    /// G, (rad/s)/(m/s²); off-diagonal zero (not estimated) with [`GSensitivityModel::PerAxis`].
    pub g_sensitivity_rad_per_s_per_m_per_s2: Matrix3<f64>,
    /// Which G model was fitted.
    pub g_sensitivity_model: GSensitivityModel,
    /// Every parameter, in the order of the [module documentation](self).
    pub parameters: Vec<Parameter>,
    /// The full covariance (21×21 or 15×15), same order.
    pub covariance: DMatrix<f64>,
    /// Per static position: measured − fitted rate, rad/s.
    pub static_residuals_rad_per_s: Vec<Vector3<f64>>,
    /// Per rate segment: measured − fitted rate, rad/s.
    pub rate_residuals_rad_per_s: Vec<Vector3<f64>>,
    /// Per axis: Σ (residual/u)².
    pub chi_squared: Vector3<f64>,
    /// Degrees of freedom per axis.
    pub degrees_of_freedom: usize,
    /// How the covariance was scaled.
    pub noise: NoiseSource,
}

impl GyroEstimate {
    /// Standard uncertainty of M, per element.
    pub fn u_scale_misalignment(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.parameters[3 * i + j].u)
    }

    /// Standard uncertainty of b, rad/s.
    pub fn u_bias_rad_per_s(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.parameters[9 + i].u)
    }

    /// Standard uncertainty of G, (rad/s)/(m/s²) (zero where not estimated).
    pub fn u_g_sensitivity_rad_per_s_per_m_per_s2(&self) -> Matrix3<f64> {
        match self.g_sensitivity_model {
            GSensitivityModel::Full => Matrix3::from_fn(|i, j| self.parameters[12 + 3 * i + j].u),
            GSensitivityModel::PerAxis => {
                Matrix3::from_diagonal(&Vector3::from_fn(|i, _| self.parameters[12 + i].u))
            }
        }
    }
}

/// Fits the gyro model to static positions and rate-table segments.
///
/// Errors: non-finite inputs, non-unit gravity directions, zero uncertainties, a table
/// rate not parallel to gravity (naming the static position or segment); a bad site; observations that do not determine every
/// parameter ([`SensorError::Degenerate`] naming it), e.g. no rate segments, or all
/// positions the same.
pub fn fit_gyros(
    statics: &[GyroStaticObservation],
    rates: &[GyroRateObservation],
    config: &GyroFitConfig,
) -> Result<GyroEstimate, SensorError> {
    const WS: &str = "gyro static position";
    const WR: &str = "gyro rate segment";
    let g = config.site.gravity_m_per_s2()?;
    for (k, o) in statics.iter().enumerate() {
        if !o.c_block_from_ned.matrix().iter().all(|x| x.is_finite()) {
            return Err(SensorError::NonFinite {
                what: WS,
                index: k,
                quantity: "orientation",
            });
        }
        check_finite(&o.mean_rate_rad_per_s, WS, k, "mean rate")?;
        check_uncertainty(&o.u_mean_rad_per_s, WS, k, "uncertainty of the mean")?;
    }
    for (k, o) in rates.iter().enumerate() {
        check_finite(&o.table_rate_block_rad_per_s, WR, k, "table rate")?;
        check_unit(&o.gravity_dir_block, WR, k, "gravity direction")?;
        check_finite(&o.mean_rate_rad_per_s, WR, k, "mean rate")?;
        check_uncertainty(&o.u_mean_rad_per_s, WR, k, "uncertainty of the mean")?;
        // The Earth-rate term below assumes a vertical table axis.
        let w = o.table_rate_block_rad_per_s;
        if w.cross(&o.gravity_dir_block).norm() > 1e-6 * w.norm() {
            return Err(SensorError::InvalidObservation {
                what: WR,
                index: k,
                quantity: "table rate",
                reason: "the table axis must be vertical (rate parallel to gravity)",
            });
        }
    }
    let up_rate = config.site.earth_rate_up_rad_per_s();
    // (true rate ω, true specific force a, measured, u) per observation, statics first.
    let mut rows: Vec<Row> = Vec::with_capacity(statics.len() + rates.len());
    for o in statics {
        let omega = config.site.earth_rate_block_rad_per_s(&o.c_block_from_ned);
        let a = -g * super::earth::gravity_dir_block(&o.c_block_from_ned);
        rows.push((omega, a, o.mean_rate_rad_per_s, o.u_mean_rad_per_s));
    }
    for o in rates {
        let omega = o.table_rate_block_rad_per_s - up_rate * o.gravity_dir_block;
        let a = -g * o.gravity_dir_block;
        rows.push((omega, a, o.mean_rate_rad_per_s, o.u_mean_rad_per_s));
    }
    let n = rows.len();
    let full = config.g_sensitivity == GSensitivityModel::Full;
    let p_axis = if full { 7 } else { 5 };
    let n_params = 3 * p_axis;
    let mut m = Matrix3::zeros();
    let mut bias = Vector3::zeros();
    let mut gs = Matrix3::zeros();
    let mut covariance = DMatrix::zeros(n_params, n_params);
    let mut residuals = vec![Vector3::zeros(); n];
    let mut chi_squared = Vector3::zeros();
    let mut dof = 0;
    for i in 0..3 {
        // Columns: ω_x, ω_y, ω_z, 1, then a_x, a_y, a_z (full) or a_i (per axis).
        let design = DMatrix::from_fn(n, p_axis, |r, c| match c {
            0..=2 => rows[r].0[c],
            3 => 1.0,
            _ if full => rows[r].1[c - 4],
            _ => rows[r].1[i],
        });
        let y = DVector::from_fn(n, |r, _| rows[r].2[i]);
        let sigma = DVector::from_fn(n, |r, _| rows[r].3[i]);
        let names: Vec<String> = (0..p_axis)
            .map(|c| match c {
                0..=2 => format!("M_{}{}", AXIS_NAMES[i], AXIS_NAMES[c]),
                3 => format!("b_{}", AXIS_NAMES[i]),
                _ if full => format!("G_{}{}", AXIS_NAMES[i], AXIS_NAMES[c - 4]),
                _ => format!("G_{}{}", AXIS_NAMES[i], AXIS_NAMES[i]),
            })
            .collect();
        let what = ["gyro x", "gyro y", "gyro z"][i];
        let fit = fit_axis(what, &names, &design, &y, &sigma, config.noise)?;
        let global: Vec<usize> = (0..p_axis)
            .map(|c| match c {
                0..=2 => 3 * i + c,
                3 => 9 + i,
                _ if full => 12 + 3 * i + (c - 4),
                _ => 12 + i,
            })
            .collect();
        for (a, &ga) in global.iter().enumerate() {
            for (b, &gb) in global.iter().enumerate() {
                covariance[(ga, gb)] = fit.covariance[(a, b)];
            }
        }
        for j in 0..3 {
            m[(i, j)] = fit.params[j];
        }
        bias[i] = fit.params[3];
        if full {
            for j in 0..3 {
                gs[(i, j)] = fit.params[4 + j];
            }
        } else {
            gs[(i, i)] = fit.params[4];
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
                format!("M_{}{}", AXIS_NAMES[i], AXIS_NAMES[j]),
                "1",
                m[(i, j)],
            ));
        }
    }
    for i in 0..3 {
        parameters.push((format!("b_{}", AXIS_NAMES[i]), "rad/s", bias[i]));
    }
    const G_UNIT: &str = "(rad/s)/(m/s²)";
    for i in 0..3 {
        if full {
            for j in 0..3 {
                parameters.push((
                    format!("G_{}{}", AXIS_NAMES[i], AXIS_NAMES[j]),
                    G_UNIT,
                    gs[(i, j)],
                ));
            }
        } else {
            parameters.push((
                format!("G_{}{}", AXIS_NAMES[i], AXIS_NAMES[i]),
                G_UNIT,
                gs[(i, i)],
            ));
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
    let rate_residuals = residuals.split_off(statics.len());
    Ok(GyroEstimate {
        scale_misalignment: m,
        bias_rad_per_s: bias,
        g_sensitivity_rad_per_s_per_m_per_s2: gs,
        g_sensitivity_model: config.g_sensitivity,
        parameters,
        covariance,
        static_residuals_rad_per_s: residuals,
        rate_residuals_rad_per_s: rate_residuals,
        chi_squared,
        degrees_of_freedom: dof,
        noise: config.noise,
    })
}
