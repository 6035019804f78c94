//! The Earth as a calibration reference: local gravity magnitude and the Earth's rotation
//! rate, projected into the block frame.
//!
//! Static accelerometer calibration uses gravity as its reference input, so the fit needs
//! the local g (not 9.81 m/s²: at 55° N, 219 m, g ≈ 9.8144 m/s², and 9.81 would look like a
//! 450 ppm scale-factor error, 4.5 times the A-30's ±100 ppm). Static gyro calibration must
//! remove the Earth rate U = 7.292115e-5 rad/s (15.04 °/h), which is a third of the DNG-15's
//! ±45 °/h drift range and therefore cannot be ignored.
//!
//! Frames: NED (north, east, down) and the block frame; orientations are C_b←n
//! (`c_block_from_ned`), see [the module overview](super).

use super::SensorError;
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// The Earth's sidereal rotation rate U, rad/s (WGS-84, NIMA TR8350.2 table 3.1).
pub const EARTH_RATE_RAD_PER_S: f64 = 7.292115e-5;

/// Standard gravity g₀, m/s² (CGPM 1901): the unit "g" in datasheet figures (mg, °/h/g).
pub const STANDARD_GRAVITY_M_PER_S2: f64 = 9.80665;

/// WGS-84 constants for the normal-gravity formula (NIMA TR8350.2, 3rd ed., tables 3.1–3.3).
mod wgs84 {
    /// Semi-major axis a, m.
    pub const A_M: f64 = 6_378_137.0;
    /// Flattening f.
    pub const F: f64 = 1.0 / 298.257_223_563;
    /// Normal gravity at the equator γₑ, m/s².
    pub const GAMMA_E_M_PER_S2: f64 = 9.780_325_335_9;
    /// Somigliana's constant k = (b·γₚ)/(a·γₑ) − 1.
    pub const K: f64 = 0.001_931_852_652_41;
    /// First eccentricity squared e².
    pub const E2: f64 = 0.006_694_379_990_14;
    /// m = ω²a²b/GM.
    pub const M: f64 = 0.003_449_786_506_84;
}

/// Normal gravity at geodetic latitude `latitude_rad` and height `height_m` above the
/// ellipsoid, m/s².
///
/// Somigliana's closed formula on the WGS-84 ellipsoid (NIMA TR8350.2 eq. 4-1):
///
/// γ₀(φ) = γₑ·(1 + k·sin²φ) / √(1 − e²·sin²φ)
///
/// with the second-order free-air height correction (TR8350.2 eq. 4-3):
///
/// γ(φ, h) = γ₀·[1 − (2/a)·(1 + f + m − 2f·sin²φ)·h + (3/a²)·h²]
///
/// Errors: non-finite inputs, |φ| > π/2, or h outside −11 km … +20 km (the correction is a
/// series for heights small against a).
///
/// ```
/// use strapcal_procedures::sensor::normal_gravity_m_per_s2;
/// let g = normal_gravity_m_per_s2(55f64.to_radians(), 219.0).unwrap();
/// assert!((g - 9.814397).abs() < 1e-6, "{g}");
/// assert!((normal_gravity_m_per_s2(0.0, 0.0).unwrap() - 9.7803253359).abs() < 1e-12);
/// ```
pub fn normal_gravity_m_per_s2(latitude_rad: f64, height_m: f64) -> Result<f64, SensorError> {
    use wgs84::*;
    if !latitude_rad.is_finite() || latitude_rad.abs() > std::f64::consts::FRAC_PI_2 {
        return Err(SensorError::InvalidArgument {
            field: "latitude",
            reason: "must be finite and within ±90°",
        });
    }
    if !height_m.is_finite() || !(-11_000.0..=20_000.0).contains(&height_m) {
        return Err(SensorError::InvalidArgument {
            field: "height_m",
            reason: "must be finite and within −11 km … +20 km",
        });
    }
    let s2 = latitude_rad.sin().powi(2);
    let gamma0 = GAMMA_E_M_PER_S2 * (1.0 + K * s2) / (1.0 - E2 * s2).sqrt();
    Ok(gamma0
        * (1.0 - (2.0 / A_M) * (1.0 + F + M - 2.0 * F * s2) * height_m
            + 3.0 * height_m.powi(2) / (A_M * A_M)))
}

/// Where the station stands: geodetic latitude and height above the WGS-84 ellipsoid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Site {
    /// Geodetic latitude, degrees, north positive.
    pub latitude_deg: f64,
    /// Height above the ellipsoid, m.
    pub height_m: f64,
}

impl Site {
    /// The thesis's example site, Chelyabinsk: 55° N, 219 m (method notes §1).
    pub const CHELYABINSK: Site = Site {
        latitude_deg: 55.0,
        height_m: 219.0,
    };

    /// Latitude in radians.
    pub fn latitude_rad(&self) -> f64 {
        self.latitude_deg.to_radians()
    }

    /// Local normal gravity magnitude, m/s² ([`normal_gravity_m_per_s2`]).
    pub fn gravity_m_per_s2(&self) -> Result<f64, SensorError> {
        normal_gravity_m_per_s2(self.latitude_rad(), self.height_m)
    }

    /// The Earth-rate vector in NED, rad/s: Ω_n = (U·cos φ, 0, −U·sin φ).
    pub fn earth_rate_ned_rad_per_s(&self) -> Vector3<f64> {
        let phi = self.latitude_rad();
        Vector3::new(
            EARTH_RATE_RAD_PER_S * phi.cos(),
            0.0,
            -EARTH_RATE_RAD_PER_S * phi.sin(),
        )
    }

    /// The Earth-rate vector in the block frame, rad/s: Ω_b = C_b←n·Ω_n.
    pub fn earth_rate_block_rad_per_s(&self, c_block_from_ned: &Rotation3<f64>) -> Vector3<f64> {
        c_block_from_ned * self.earth_rate_ned_rad_per_s()
    }

    /// The vertical (up) component of the Earth rate, U·sin φ, rad/s: what a block turning
    /// about a vertical axis senses on average over whole revolutions.
    pub fn earth_rate_up_rad_per_s(&self) -> f64 {
        EARTH_RATE_RAD_PER_S * self.latitude_rad().sin()
    }
}

impl Default for Site {
    /// [`Site::CHELYABINSK`].
    fn default() -> Self {
        Site::CHELYABINSK
    }
}

/// C_b←n for a level block whose X axis points at `heading_rad` (from north towards east),
/// Y to the right and Z down (the FRD body frame): C_b←n = R_z(ψ)ᵀ.
///
/// ```
/// use strapcal_procedures::sensor::earth::level_block_from_ned;
/// let c = level_block_from_ned(90f64.to_radians());
/// // Heading east: north is along −Y of the block.
/// let north = c * nalgebra::Vector3::x();
/// assert!((north - nalgebra::Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
/// ```
pub fn level_block_from_ned(heading_rad: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), heading_rad).transpose()
}

/// The gravity direction in the block frame, C_b←n·(0, 0, 1) (unit, pointing down).
pub fn gravity_dir_block(c_block_from_ned: &Rotation3<f64>) -> Vector3<f64> {
    c_block_from_ned * Vector3::z()
}

/// The specific force a static block senses, m/s²: a = −g·gravity_dir (it points up).
pub fn static_specific_force_m_per_s2(
    gravity_dir_block: &Vector3<f64>,
    g_m_per_s2: f64,
) -> Vector3<f64> {
    -g_m_per_s2 * gravity_dir_block
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn somigliana_at_the_poles_and_height_gradient() {
        // γₚ = 9.8321849378 m/s² (TR8350.2 table 3.4).
        let gp = normal_gravity_m_per_s2(std::f64::consts::FRAC_PI_2, 0.0).unwrap();
        assert!((gp - 9.832_184_937_8).abs() < 1e-9, "{gp}");
        // Free-air gradient ≈ −3.086e-6 (m/s²)/m.
        let g0 = normal_gravity_m_per_s2(0.96, 0.0).unwrap();
        let g1 = normal_gravity_m_per_s2(0.96, 1000.0).unwrap();
        assert!(((g1 - g0) / 1000.0 + 3.086e-6).abs() < 0.01e-6);
        assert!(normal_gravity_m_per_s2(f64::NAN, 0.0).is_err());
        assert!(normal_gravity_m_per_s2(0.0, 1e6).is_err());
    }

    #[test]
    fn earth_rate_in_a_level_block() {
        let site = Site::default();
        let c = level_block_from_ned(0.0);
        let w = site.earth_rate_block_rad_per_s(&c);
        let phi = 55f64.to_radians();
        assert!((w.x - EARTH_RATE_RAD_PER_S * phi.cos()).abs() < 1e-18);
        assert!((w.z + EARTH_RATE_RAD_PER_S * phi.sin()).abs() < 1e-18);
        assert!((w.norm() - EARTH_RATE_RAD_PER_S).abs() < 1e-18);
        assert!((gravity_dir_block(&c) - Vector3::z()).norm() < 1e-15);
    }
}
