//! Sensor-level calibration: the accelerometer and gyro error models of a strapdown block,
//! estimated by linear least squares with full parameter covariances (method notes §1, §2).
//!
//! The channel calibration ([`crate::channel`]) makes the ADC path read true volts; this
//! module turns averaged sensor readings taken in known positions (and, for the gyros, at
//! known table rates) into the sensors' own errors, which is what a navigation system needs
//! (method notes §4: an uncompensated gyro drift ε makes the position error grow as
//! ΔS = (εR/ω₀)(sin ω₀t − ω₀t), an accelerometer bias δa gives a Schuler oscillation of
//! amplitude δa/ω₀²).
//!
//! # Frames and conventions
//!
//! * **Block frame**: the sensor block's axes X, Y, Z, right-handed; accelerometer i and gyro
//!   i measure along axis i. Every vector here is in the block frame unless its name says
//!   otherwise.
//! * **NED**: the local navigation frame (north, east, down). Orientations are rotations
//!   `c_block_from_ned` (C_b←n: a vector's NED components in, its block components out).
//!   ENU is not used anywhere.
//! * A **static position** is given by the gravity direction in the block frame,
//!   `gravity_dir_block` = C_b←n·(0, 0, 1) (unit vector pointing down). A static
//!   accelerometer measures the specific force a = −g·gravity_dir_block (it points up).
//! * A **rate** is a vector in rad/s in the block frame.
//! * SI units throughout (m/s², rad/s); unit suffixes in names. Conversions to the datasheet
//!   units (mg, ppm, °/h, °/h/g, %, mrad) happen only in [`limits`].
//! * Uncertainties are standard uncertainties (k = 1).
//!
//! # Pieces
//!
//! | file | what |
//! |---|---|
//! | [`channel_errors`] | the ADC channel calibration's uncertainty added to the fits |
//! | [`earth`] | WGS-84 normal gravity, Earth rate, its projection into the block frame |
//! | [`positions`] | the 6-, 12- and 24-position sets and rate-table segment plans |
//! | [`accel`] | f = S·a + b (+ χ·A·A⊥): 12 or 15 parameters from static positions |
//! | [`gyro`] | ω_meas = M·ω + b + G·a: bias, scale/misalignment, g-sensitivity |
//! | [`limits`] | datasheet limits per block model and the pass/fail/marginal records |
//! | [`plausibility`] | is a segment or fit physically plausible (unit errors, swapped axes)? |
//! | [`segments`] | recorded segments → averaged observations; verification residuals |
//! | [`stillness`] | static detection (motion test on the noise) and the wrong-face-up check |
//! | [`turning`] | a rate step's scatter after the turning Earth rate (sinusoid fit, windows) |

pub mod accel;
pub mod channel_errors;
pub mod earth;
pub mod gyro;
pub mod limits;
pub(crate) mod lsq;
pub mod plausibility;
pub mod positions;
pub mod segments;
pub mod stillness;
pub mod turning;

pub use accel::{AccelEstimate, AccelFitConfig, AccelModel, AccelObservation, fit_accelerometers};
pub use earth::{EARTH_RATE_RAD_PER_S, STANDARD_GRAVITY_M_PER_S2, Site, normal_gravity_m_per_s2};
pub use gyro::{
    GSensitivityModel, GyroEstimate, GyroFitConfig, GyroRateObservation, GyroStaticObservation,
    fit_gyros,
};
pub use limits::{
    AccelLimits, DEG_PER_H_PER_RAD_PER_S, GyroLimits, MG_PER_M_PER_S2, SensorModel,
    accel_measurements, gyro_measurements,
};
pub use positions::{
    RateSegment, orientation_from_gravity_dir, rate_table_segments, six_positions,
    twelve_positions, twenty_four_positions,
};

use thiserror::Error;

/// Axis names used in parameter names and messages, in block-frame order.
pub const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

/// Why a sensor-level fit could not be carried out.
///
/// Messages name the input (which observation list, which entry) and, for degenerate
/// position sets, the parameter the positions fail to determine.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SensorError {
    /// An input value was NaN or infinite.
    #[error("{what} #{index}: non-finite {quantity}")]
    NonFinite {
        /// Which input list, e.g. "accelerometer position".
        what: &'static str,
        /// 0-based index of the entry in that list.
        index: usize,
        /// Which quantity of the entry, e.g. "mean specific force".
        quantity: &'static str,
    },
    /// An input value is finite but unusable (zero uncertainty, not a unit vector, ...).
    #[error("{what} #{index}: invalid {quantity}: {reason}")]
    InvalidObservation {
        /// Which input list.
        what: &'static str,
        /// 0-based index of the entry in that list.
        index: usize,
        /// Which quantity of the entry.
        quantity: &'static str,
        /// Why it is unusable.
        reason: &'static str,
    },
    /// Fewer observations than parameters (or no degrees of freedom left when the noise is
    /// to be estimated from the residuals).
    #[error("{what}: {got} observation(s), need at least {need}")]
    TooFewObservations {
        /// Which fit, e.g. "accelerometer x".
        what: &'static str,
        /// Observations given.
        got: usize,
        /// Observations needed.
        need: usize,
    },
    /// The positions or rates do not determine every parameter (e.g. all positions the same).
    #[error("{what}: degenerate positions: {reason}")]
    Degenerate {
        /// Which fit.
        what: &'static str,
        /// Which parameter is not determined, and how badly.
        reason: String,
    },
    /// A configuration value is out of range.
    #[error("invalid {field}: {reason}")]
    InvalidArgument {
        /// The offending field.
        field: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
}

/// Where the σ² that scales the parameter covariance comes from.
///
/// The covariance of a weighted linear least-squares fit is C = σ²·(AᵀWA)⁻¹ with
/// W = diag(1/u²) built from the per-observation uncertainties u.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NoiseSource {
    /// σ² = 1: the caller's per-observation uncertainties (from averaging the samples of each
    /// position) are taken as correct. The default, because the minimal 6-position set leaves
    /// only 2 degrees of freedom per axis (1 with χ): a σ² estimated from so few residuals is
    /// itself uncertain by ±100 % and would make the reported uncertainties unreliable
    /// (Student-t with 2 d.o.f., far from 95 % coverage at k = 2). The residual χ² is still
    /// reported so the caller can check the model.
    #[default]
    Given,
    /// σ² = χ²/(n − p) per axis (the Birge ratio squared): the given uncertainties are only
    /// relative weights and their scale comes from the residuals. Use with many positions
    /// (dof ≥ ~10) or when the per-sample noise is not known.
    Residuals,
}

/// One estimated parameter, as reported.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    /// Name, e.g. "S_xy" or "b_z" (see the estimate's documentation for the list).
    pub name: String,
    /// Unit of `value` and `u`, e.g. "m/s²" or "1".
    pub unit: &'static str,
    /// Estimated value.
    pub value: f64,
    /// Standard uncertainty (square root of the covariance diagonal).
    pub u: f64,
}

/// Checks that every component is finite.
pub(crate) fn check_finite(
    v: &nalgebra::Vector3<f64>,
    what: &'static str,
    index: usize,
    quantity: &'static str,
) -> Result<(), SensorError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(SensorError::NonFinite {
            what,
            index,
            quantity,
        })
    }
}

/// Checks that every component is finite and > 0 (a usable standard uncertainty).
pub(crate) fn check_uncertainty(
    v: &nalgebra::Vector3<f64>,
    what: &'static str,
    index: usize,
    quantity: &'static str,
) -> Result<(), SensorError> {
    check_finite(v, what, index, quantity)?;
    if v.iter().all(|&x| x > 0.0) {
        Ok(())
    } else {
        Err(SensorError::InvalidObservation {
            what,
            index,
            quantity,
            reason: "every component must be > 0",
        })
    }
}

/// Checks that a direction is finite and a unit vector to within 1e-6.
pub(crate) fn check_unit(
    v: &nalgebra::Vector3<f64>,
    what: &'static str,
    index: usize,
    quantity: &'static str,
) -> Result<(), SensorError> {
    check_finite(v, what, index, quantity)?;
    if (v.norm() - 1.0).abs() <= 1e-6 {
        Ok(())
    } else {
        Err(SensorError::InvalidObservation {
            what,
            index,
            quantity,
            reason: "must be a unit vector (|v| = 1 within 1e-6)",
        })
    }
}
