//! Position sets for static calibration and segment plans for the rate table.
//!
//! A position is an orientation C_b←n (`c_block_from_ned`); the accelerometer fit needs
//! only its gravity direction [`gravity_dir_block`](super::earth::gravity_dir_block), the
//! gyro fit also its heading (for the Earth rate).
//!
//! * [`six_positions`]: ±X, ±Y, ±Z up — the minimum for the 12-parameter accelerometer
//!   model. Every position has one non-zero specific-force component, so A·A⊥ = 0 and the
//!   pendulosity χ is **not** determined.
//! * [`twelve_positions`]: the 12 edge positions, the block tipped 45° so gravity lies along
//!   a face diagonal (±1, ±1, 0)/√2 and its permutations; A·A⊥ = ±g²/2 for each pair of
//!   axes, so χ is determined.
//! * [`twenty_four_positions`]: the 24 orientations of the cube rotation group: each face up
//!   at the four headings 0°, 90°, 180°, 270°. For the accelerometers this is the six
//!   gravity directions four times (uncertainty ÷ 2); for the gyros the headings average the
//!   horizontal Earth rate.
//!
//! Sets can be concatenated (six + twelve gives 18 positions with χ determined).

use nalgebra::{Rotation3, Unit, Vector3};

use super::SensorError;

/// C_b←n of a block whose gravity direction in the block frame is `gravity_dir_block`
/// (any non-zero vector; it is normalised), turned by `heading_rad` about the vertical:
/// C_b←n = R_tilt·R_z(ψ)ᵀ, where R_tilt is the smallest rotation taking (0, 0, 1) to the
/// gravity direction (R_x(π) when it is −Z).
pub fn orientation_from_gravity_dir(
    gravity_dir_block: &Vector3<f64>,
    heading_rad: f64,
) -> Result<Rotation3<f64>, SensorError> {
    let n = gravity_dir_block.norm();
    if !(n.is_finite() && n > 0.0 && heading_rad.is_finite()) {
        return Err(SensorError::InvalidArgument {
            field: "gravity_dir_block / heading_rad",
            reason: "must be finite, the direction non-zero",
        });
    }
    let d = gravity_dir_block / n;
    let tilt = if (d + Vector3::z()).norm() < 1e-12 {
        Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    } else {
        Rotation3::rotation_between(&Vector3::z(), &d).unwrap_or_else(Rotation3::identity)
    };
    Ok(tilt * super::earth::level_block_from_ned(heading_rad))
}

fn at_heading(dirs: &[Vector3<f64>], heading_rad: f64) -> Vec<Rotation3<f64>> {
    dirs.iter()
        .filter_map(|d| orientation_from_gravity_dir(d, heading_rad).ok())
        .collect()
}

/// The six face directions ±X, ±Y, ±Z, in that order.
fn faces() -> [Vector3<f64>; 6] {
    [
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
    ]
}

/// Six positions, gravity along +X, −X, +Y, −Y, +Z, −Z of the block, heading 0.
pub fn six_positions() -> Vec<Rotation3<f64>> {
    at_heading(&faces(), 0.0)
}

/// Twelve edge positions, gravity along (±1, ±1, 0)/√2, (±1, 0, ±1)/√2, (0, ±1, ±1)/√2,
/// heading 0.
pub fn twelve_positions() -> Vec<Rotation3<f64>> {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let mut dirs = Vec::with_capacity(12);
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        for (si, sj) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let mut d = Vector3::zeros();
            d[i] = si * h;
            d[j] = sj * h;
            dirs.push(d);
        }
    }
    at_heading(&dirs, 0.0)
}

/// The 24 cube orientations: each of the six face positions at headings 0°, 90°, 180°, 270°.
pub fn twenty_four_positions() -> Vec<Rotation3<f64>> {
    (0..4)
        .flat_map(|k| at_heading(&faces(), k as f64 * std::f64::consts::FRAC_PI_2))
        .collect()
}

/// One rate-table segment: the block mounted with a table axis along a block axis, the
/// table axis vertical.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateSegment {
    /// The table's rate vector in the block frame, rad/s (relative to the Earth).
    pub table_rate_block_rad_per_s: Vector3<f64>,
    /// The gravity direction in the block frame during the segment (unit).
    pub gravity_dir_block: Vector3<f64>,
}

/// Segments at every rate in `rates_rad_per_s` and its negative about each block axis, the
/// axis pointing up (gravity along −axis): 3 × 2 × `rates_rad_per_s.len()` segments, axis X
/// first.
pub fn rate_table_segments(rates_rad_per_s: &[f64]) -> Vec<RateSegment> {
    let mut out = Vec::with_capacity(6 * rates_rad_per_s.len());
    for axis in 0..3 {
        let e = Unit::new_unchecked(Vector3::ith(axis, 1.0));
        for &r in rates_rad_per_s {
            for sign in [1.0, -1.0] {
                out.push(RateSegment {
                    table_rate_block_rad_per_s: e.into_inner() * (sign * r),
                    gravity_dir_block: -e.into_inner(),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::earth::gravity_dir_block;

    #[test]
    fn sets_have_the_stated_gravity_directions() {
        let six = six_positions();
        assert_eq!(six.len(), 6);
        for (c, d) in six.iter().zip(faces()) {
            assert!((gravity_dir_block(c) - d).norm() < 1e-12);
        }
        let twelve = twelve_positions();
        assert_eq!(twelve.len(), 12);
        for c in &twelve {
            let g = gravity_dir_block(c);
            assert_eq!(g.iter().filter(|x| x.abs() > 0.7).count(), 2);
        }
        let all = twenty_four_positions();
        assert_eq!(all.len(), 24);
        // All 24 are distinct rotations.
        for i in 0..24 {
            for j in 0..i {
                assert!((all[i].matrix() - all[j].matrix()).norm() > 1e-6);
            }
        }
        assert_eq!(rate_table_segments(&[0.1, 0.5]).len(), 12);
    }
}
