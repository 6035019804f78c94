//! Physical plausibility of recorded sensor segments and of a fit: is this what a block
//! within (a wide margin of) its datasheet limits can read at this site?
//!
//! An offline fit (`strapcal fit`) takes numbers from a file, where a wrong unit or a
//! swapped column fits without complaint and gives absurd coefficients (specific force in g:
//! a scale-factor error of −898 000 ppm). These checks compare each segment mean with what
//! the segment's known position and table rate make a block read, and name the likely cause.
//!
//! # Thresholds (from the physics and [`SensorModel`])
//!
//! A block at its datasheet limits reads, for a true input x (specific force a or rate ω),
//! `S·x + b (+ G·a)` instead of x, so its reading departs from x by at most
//!
//! * accelerometers: D_f = √3·b_max + ‖S − I‖_F·g, with ‖S − I‖_F = √(3·k_max² + 6·m_max²)
//!   (every scale-factor error k and misalignment m at its limit). A-30 (10 mg, 100 ppm,
//!   1 mrad): D_f = 0.170 + 0.024 = 0.194 m/s² (≈ 2.0 % of g);
//! * gyros: D_ω(|ω|) = ‖M − I‖_F·|ω| + √3·b_max + 3·G_max·g, with
//!   ‖M − I‖_F = √(3·k_max² + 6·m_max²) (DNG-15: 7.25 %, 1 mrad → 0.126), b_max = 45 °/h,
//!   G_max = 5 (°/h)/g (all nine elements at the limit: 3·G_max·g = 15 °/h).
//!
//! A segment is refused when |x̄ − x| > [`MARGIN`]·D + [`NOISE_K`]·|u|, u the standard
//! uncertainty of the segment mean. The margin of 3 keeps a block that is out of its limits
//! (which must be fitted, then fail verification) well inside, while the unit errors this
//! guards against are an order of magnitude beyond: g for m/s² moves |f| by 8.8 m/s² (45·D_f),
//! °/s for rad/s multiplies a rate by 57.3, swapping up and down moves f by 2g.
//!
//! The χ² of a fit with the noise as given (σ² = 1) follows χ²(ν) per axis when the model
//! and the uncertainties are right; [`check_chi_squared`] refuses P(χ²(ν) ≥ χ²) < [`CHI2_P`]
//! (10⁻⁶: a good block is refused once in a million axes) and, to leave room for noise that
//! is not quite white, χ² > [`CHI2_MIN_RATIO`]·ν as well.
//!
//! `--noise residuals` rescales the uncertainties by the residuals; with ν degrees of
//! freedom the k = 2 interval then covers P(|t_ν| ≤ 2): 0.82 at ν = 2, 0.90 at ν = 5,
//! 0.927 at ν = 10, 0.9545 for ν → ∞. [`MIN_DOF_RESIDUAL_NOISE`] = 10 keeps the coverage
//! within 3 points of the nominal 95 %.

use std::fmt;

use nalgebra::Vector3;

use super::STANDARD_GRAVITY_M_PER_S2 as G0;
use super::limits::{AccelLimits, DEG_PER_H_PER_RAD_PER_S, GyroLimits, MG_PER_M_PER_S2};
use crate::allan::chi_squared_cdf;

/// Multiple of the datasheet worst case beyond which a segment is refused.
pub const MARGIN: f64 = 3.0;

/// Multiple of the segment mean's standard uncertainty added to the tolerance.
pub const NOISE_K: f64 = 5.0;

/// Tail probability below which a fit's χ² is refused.
pub const CHI2_P: f64 = 1e-6;

/// χ²/ν at or below which a fit's χ² is never refused.
pub const CHI2_MIN_RATIO: f64 = 5.0;

/// Fewest degrees of freedom per axis for `--noise residuals` (coverage ≥ 0.927 at k = 2).
pub const MIN_DOF_RESIDUAL_NOISE: usize = 10;

/// ‖S − I‖_F of a triad with every scale error at `scale` and misalignment at `mis`.
fn frobenius_at_limits(scale: f64, mis: f64) -> f64 {
    (3.0 * scale * scale + 6.0 * mis * mis).sqrt()
}

/// D_f: the largest |f − a| of a static accelerometer triad at its limits, m/s².
pub fn accel_worst_case_mps2(limits: &AccelLimits, g_mps2: f64) -> f64 {
    let bias = limits.bias_mg / MG_PER_M_PER_S2;
    let s = frobenius_at_limits(
        limits.scale_error_ppm * 1e-6,
        limits.misalignment_mrad * 1e-3,
    );
    3f64.sqrt() * bias + s * g_mps2
}

/// D_ω(|ω|): the largest |ω_meas − ω| of a gyro triad at its limits at true rate
/// `rate_rad_s` (magnitude), rad/s.
pub fn gyro_worst_case_rad_s(limits: &GyroLimits, rate_rad_s: f64, g_mps2: f64) -> f64 {
    let m = frobenius_at_limits(
        limits.scale_error_percent * 1e-2,
        limits.misalignment_mrad * 1e-3,
    );
    let bias = limits.bias_deg_per_h / DEG_PER_H_PER_RAD_PER_S;
    let g_sens = 3.0 * limits.g_sensitivity_deg_per_h_per_g / DEG_PER_H_PER_RAD_PER_S * g_mps2 / G0;
    m * rate_rad_s + 3f64.sqrt() * bias + g_sens
}

/// The likely cause of an implausible segment or fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Cause {
    /// |f| ≈ g/g₀: the specific force is in g.
    ForceInG,
    /// |f| ≈ 1000·g/g₀: the specific force is in mg.
    ForceInMilliG,
    /// f ≈ −a: the down columns point up.
    UpDownSwapped,
    /// |f| ≈ g but in another direction.
    WrongOrientation,
    /// Measured rate ≈ 57.3 × expected.
    RateInDegPerS,
    /// Measured rate ≈ expected / 57.3.
    TableRateInDegPerS,
    /// Measured rate ≈ −expected.
    RateReversed,
    /// Nothing recognisable.
    Unknown,
}

impl Cause {
    /// The hint printed after the numbers.
    pub fn hint(self) -> &'static str {
        match self {
            Cause::ForceInG => "specific force in g instead of m/s²?",
            Cause::ForceInMilliG => "specific force in mg instead of m/s²?",
            Cause::UpDownSwapped => "up and down swapped? (S ≈ −I)",
            Cause::WrongOrientation => {
                "the down_x..z columns do not match the position (axes swapped or mislabelled)?"
            }
            Cause::RateInDegPerS => "°/s instead of rad/s?",
            Cause::TableRateInDegPerS => "table rate in °/s?",
            Cause::RateReversed => "rate sign reversed (table turning the other way)?",
            Cause::Unknown => {
                "wrong units, a mislabelled segment, or a block far out of its limits?"
            }
        }
    }
}

/// Why a segment or a fit is not physically plausible.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Implausible {
    /// A static segment's mean specific force is far from −g·down.
    SpecificForce {
        /// Mean specific force, m/s².
        measured_mps2: Vector3<f64>,
        /// What the position makes a perfect block read, m/s².
        expected_mps2: Vector3<f64>,
        /// Local gravity, m/s².
        g_mps2: f64,
        /// The tolerance on |measured − expected|, m/s².
        tolerance_mps2: f64,
        /// Likely cause.
        cause: Cause,
    },
    /// A segment's mean rate is far from its table rate plus the Earth rate.
    Rate {
        /// Mean rate, rad/s.
        measured_rad_s: Vector3<f64>,
        /// Table rate + Earth rate, rad/s.
        expected_rad_s: Vector3<f64>,
        /// True for a rate-table segment, false for a static one.
        table: bool,
        /// The tolerance on |measured − expected|, rad/s.
        tolerance_rad_s: f64,
        /// Likely cause.
        cause: Cause,
    },
    /// A fit's χ² far above its degrees of freedom.
    ChiSquared {
        /// Axis 0..=2.
        axis: usize,
        /// χ² of the axis.
        chi_squared: f64,
        /// Degrees of freedom ν.
        dof: usize,
        /// P(χ²(ν) ≥ χ²).
        p_value: f64,
    },
}

impl fmt::Display for Implausible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Implausible::SpecificForce {
                measured_mps2,
                expected_mps2,
                g_mps2,
                tolerance_mps2,
                cause,
            } => write!(
                f,
                "|f| = {:.2} m/s² vs local g {g_mps2:.2}, {:.1}° from the expected up \
                 direction (|f − expected| = {:.3} m/s², tolerance {tolerance_mps2:.3}): {}",
                measured_mps2.norm(),
                angle_deg(measured_mps2, expected_mps2),
                (measured_mps2 - expected_mps2).norm(),
                cause.hint()
            ),
            Implausible::Rate {
                measured_rad_s,
                expected_rad_s,
                table,
                tolerance_rad_s,
                cause,
            } => write!(
                f,
                "|ω| = {:.3e} rad/s vs {} {:.3e} rad/s (|ω − expected| = {:.3e} rad/s, \
                 tolerance {tolerance_rad_s:.3e}): {}",
                measured_rad_s.norm(),
                if *table {
                    "table rate + Earth rate"
                } else {
                    "Earth rate (static)"
                },
                expected_rad_s.norm(),
                (measured_rad_s - expected_rad_s).norm(),
                cause.hint()
            ),
            Implausible::ChiSquared {
                axis,
                chi_squared,
                dof,
                p_value,
            } => write!(
                f,
                "axis {}: χ² = {chi_squared:.4} at {dof} degrees of freedom (P = {p_value:.1e}): \
                 the segments disagree with the model far beyond their noise",
                super::AXIS_NAMES[*axis]
            ),
        }
    }
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let n = a.norm() * b.norm();
    if n == 0.0 {
        return 0.0;
    }
    (a.dot(b) / n).clamp(-1.0, 1.0).acos().to_degrees()
}

/// `|x − target| ≤ 20 % of target`.
fn near(x: f64, target: f64) -> bool {
    (x - target).abs() <= 0.2 * target
}

/// Checks a static segment's mean specific force `measured_mps2` (standard uncertainty
/// `u_mps2`) against −g·`down_block`.
pub fn check_static_specific_force(
    measured_mps2: &Vector3<f64>,
    u_mps2: &Vector3<f64>,
    down_block: &Vector3<f64>,
    g_mps2: f64,
    limits: &AccelLimits,
) -> Result<(), Implausible> {
    let expected = -g_mps2 * down_block;
    let tolerance = MARGIN * accel_worst_case_mps2(limits, g_mps2) + NOISE_K * u_mps2.norm();
    if (measured_mps2 - expected).norm() <= tolerance {
        return Ok(());
    }
    let magnitude = measured_mps2.norm();
    let cos = if magnitude > 0.0 {
        measured_mps2.dot(&expected) / (magnitude * g_mps2)
    } else {
        0.0
    };
    let cause = if near(magnitude, g_mps2 / G0) {
        Cause::ForceInG
    } else if near(magnitude, 1e3 * g_mps2 / G0) {
        Cause::ForceInMilliG
    } else if near(magnitude, g_mps2) && cos < -0.9 {
        Cause::UpDownSwapped
    } else if near(magnitude, g_mps2) {
        Cause::WrongOrientation
    } else {
        Cause::Unknown
    };
    Err(Implausible::SpecificForce {
        measured_mps2: *measured_mps2,
        expected_mps2: expected,
        g_mps2,
        tolerance_mps2: tolerance,
        cause,
    })
}

/// Checks a segment's mean rate `measured_rad_s` (standard uncertainty `u_rad_s`) against
/// `expected_rad_s` (table rate + Earth rate, block frame); `table`: a rate-table segment.
pub fn check_rate(
    measured_rad_s: &Vector3<f64>,
    u_rad_s: &Vector3<f64>,
    expected_rad_s: &Vector3<f64>,
    table: bool,
    g_mps2: f64,
    limits: &GyroLimits,
) -> Result<(), Implausible> {
    let tolerance = MARGIN * gyro_worst_case_rad_s(limits, expected_rad_s.norm(), g_mps2)
        + NOISE_K * u_rad_s.norm();
    if (measured_rad_s - expected_rad_s).norm() <= tolerance {
        return Ok(());
    }
    let deg = 180.0 / std::f64::consts::PI;
    let (m, e) = (measured_rad_s.norm(), expected_rad_s.norm());
    let cause = if table && near(m, e * deg) {
        Cause::RateInDegPerS
    } else if table && near(m, e / deg) {
        Cause::TableRateInDegPerS
    } else if table && near(m, e) && measured_rad_s.dot(expected_rad_s) < 0.0 {
        Cause::RateReversed
    } else if !table && m > tolerance {
        Cause::RateInDegPerS
    } else {
        Cause::Unknown
    };
    Err(Implausible::Rate {
        measured_rad_s: *measured_rad_s,
        expected_rad_s: *expected_rad_s,
        table,
        tolerance_rad_s: tolerance,
        cause,
    })
}

/// Checks a fit's χ² per axis at `dof` degrees of freedom (σ² = 1, the noise as given):
/// refused when P(χ²(ν) ≥ χ²) < [`CHI2_P`] and χ² > [`CHI2_MIN_RATIO`]·ν. ν = 0 passes.
pub fn check_chi_squared(chi_squared: &Vector3<f64>, dof: usize) -> Result<(), Implausible> {
    if dof == 0 {
        return Ok(());
    }
    let nu = dof as f64;
    for axis in 0..3 {
        let x = chi_squared[axis];
        let p_value = if x.is_finite() {
            1.0 - chi_squared_cdf(x, nu)
        } else {
            0.0
        };
        if !(x <= CHI2_MIN_RATIO * nu || p_value >= CHI2_P) {
            return Err(Implausible::ChiSquared {
                axis,
                chi_squared: x,
                dof,
                p_value,
            });
        }
    }
    Ok(())
}

/// Whether `--noise residuals` may be used with `dof` degrees of freedom per axis.
pub fn residual_noise_allowed(dof: usize) -> bool {
    dof >= MIN_DOF_RESIDUAL_NOISE
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::SensorModel;

    fn model() -> SensorModel {
        SensorModel::default()
    }

    #[test]
    fn worst_cases_match_the_documented_figures() {
        let m = model();
        let d = accel_worst_case_mps2(&m.accel, G0);
        assert!((d - 0.194).abs() < 1e-3, "{d}");
        let w = gyro_worst_case_rad_s(&m.gyro, 0.0, G0) * DEG_PER_H_PER_RAD_PER_S;
        assert!((w - (3f64.sqrt() * 45.0 + 15.0)).abs() < 1e-9, "{w}");
    }

    #[test]
    fn unit_errors_are_named() {
        let m = model();
        let g = 9.81;
        let down = Vector3::new(0.0, 0.0, 1.0);
        let u = Vector3::repeat(1e-4);
        let cause = |f: Vector3<f64>| match check_static_specific_force(&f, &u, &down, g, &m.accel)
        {
            Err(Implausible::SpecificForce { cause, .. }) => Some(cause),
            _ => None,
        };
        assert_eq!(cause(Vector3::new(0.01, 0.0, -g)), None);
        assert_eq!(cause(Vector3::new(0.0, 0.0, -1.0)), Some(Cause::ForceInG));
        assert_eq!(
            cause(Vector3::new(0.0, 0.0, -1000.3)),
            Some(Cause::ForceInMilliG)
        );
        assert_eq!(cause(Vector3::new(0.0, 0.0, g)), Some(Cause::UpDownSwapped));
        assert_eq!(
            cause(Vector3::new(g, 0.0, 0.0)),
            Some(Cause::WrongOrientation)
        );

        let table = Vector3::new(0.0, 0.0, 0.5);
        let rate = |w: Vector3<f64>| match check_rate(&w, &u, &table, true, g, &m.gyro) {
            Err(Implausible::Rate { cause, .. }) => Some(cause),
            _ => None,
        };
        assert_eq!(rate(table * 1.07), None);
        assert_eq!(rate(table.map(f64::to_degrees)), Some(Cause::RateInDegPerS));
        assert_eq!(
            rate(table.map(f64::to_radians)),
            Some(Cause::TableRateInDegPerS)
        );
        assert_eq!(rate(-table), Some(Cause::RateReversed));
    }

    #[test]
    fn chi_squared_refuses_only_far_tails() {
        assert!(check_chi_squared(&Vector3::new(2.0, 9.9, 0.1), 2).is_ok());
        assert!(check_chi_squared(&Vector3::new(150.0, 1.0, 1.0), 2).is_err());
        assert!(check_chi_squared(&Vector3::new(1e9, 1.0, 1.0), 0).is_ok());
        // 27.6 at ν = 2 is P = 1e-6, but below 5·ν = 10? No: 27.6 > 10, so refused.
        assert!(check_chi_squared(&Vector3::new(28.0, 1.0, 1.0), 2).is_err());
        assert!(check_chi_squared(&Vector3::new(f64::NAN, 1.0, 1.0), 2).is_err());
        assert!(!residual_noise_allowed(2) && residual_noise_allowed(10));
    }
}
