//! [`Orientation`]: where the block's axes point, as the rotation C_b←n (block ← NED).
//!
//! Kept as an `nalgebra::Rotation3<f64>`, the type `procedures::sensor` uses, with checked
//! constructors, the Euler angles of the serial positioner protocol and an operator-readable
//! description ("+Z up, X north").

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::BlockAxis;
use crate::{Error, ErrorKind, Result};

/// An orientation of the block: C_b←n (`c_block_from_ned`), NED components in, block
/// components out. See [the module overview](super) for the frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orientation {
    c_block_from_ned: Rotation3<f64>,
}

impl Orientation {
    /// From a rotation C_b←n (a `procedures::sensor::positions` position as it is); the
    /// matrix must be finite, orthonormal to 1e-6 and right-handed.
    pub fn from_c_block_from_ned(c_block_from_ned: Rotation3<f64>) -> Result<Self> {
        let m = c_block_from_ned.matrix();
        let ok = m.iter().all(|x| x.is_finite())
            && (m.transpose() * m - Matrix3::identity()).norm() < 1e-6
            && m.determinant() > 0.0;
        if !ok {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("orientation is not a rotation matrix: {m:?}"),
            ));
        }
        Ok(Self { c_block_from_ned })
    }

    /// From a row-major 3×3 C_b←n.
    pub fn from_rows(rows: [[f64; 3]; 3]) -> Result<Self> {
        let m = Matrix3::from_row_iterator(rows.iter().flatten().copied());
        Self::from_c_block_from_ned(Rotation3::from_matrix_unchecked(m))
    }

    /// The block at rest as the simulated block sits without a rig: level, Z up, X north,
    /// Y west; C_b←n = diag(1, −1, −1).
    pub fn z_up_x_north() -> Self {
        Self {
            c_block_from_ned: Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(
                &Vector3::new(1.0, -1.0, -1.0),
            )),
        }
    }

    /// From Euler angles, intrinsic Z-Y-X (yaw ψ about the NED down axis, then pitch θ about
    /// the new Y, then roll φ about the new X), degrees:
    /// C_n←b = R_z(ψ)·R_y(θ)·R_x(φ), C_b←n = C_n←bᵀ. All zero: X north, Y east, Z down.
    pub fn from_euler_zyx_deg(roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> Result<Self> {
        if ![roll_deg, pitch_deg, yaw_deg].iter().all(|a| a.is_finite()) {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("Euler angles must be finite: {roll_deg} {pitch_deg} {yaw_deg}"),
            ));
        }
        let c_ned_from_block = Rotation3::from_euler_angles(
            roll_deg.to_radians(),
            pitch_deg.to_radians(),
            yaw_deg.to_radians(),
        );
        Ok(Self {
            c_block_from_ned: c_ned_from_block.transpose(),
        })
    }

    /// The Euler angles of [`Orientation::from_euler_zyx_deg`], (roll, pitch, yaw) in degrees,
    /// pitch in [−90°, 90°]. At pitch ±90° (gimbal lock) roll and yaw are not unique; the
    /// pair returned gives the same rotation.
    pub fn euler_zyx_deg(&self) -> (f64, f64, f64) {
        let (r, p, y) = self.c_block_from_ned.transpose().euler_angles();
        // + 0.0 turns −0 into +0, so prompts and POS lines never show "-0.000".
        (
            r.to_degrees() + 0.0,
            p.to_degrees() + 0.0,
            y.to_degrees() + 0.0,
        )
    }

    /// The orientation whose gravity direction in the block frame is `gravity_dir_block`
    /// (non-zero; normalised), turned by `heading_deg` about the vertical:
    /// C_b←n = R_tilt·R_z(ψ)ᵀ with R_tilt the smallest rotation taking (0, 0, 1) to the
    /// gravity direction (R_x(π) for −Z). The same construction as
    /// `procedures::sensor::orientation_from_gravity_dir`.
    pub fn from_gravity_dir_block(
        gravity_dir_block: &Vector3<f64>,
        heading_deg: f64,
    ) -> Result<Self> {
        let n = gravity_dir_block.norm();
        if !(n.is_finite() && n > 0.0 && heading_deg.is_finite()) {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                "gravity direction must be finite and non-zero, heading finite",
            ));
        }
        let d = gravity_dir_block / n;
        let tilt = if (d + Vector3::z()).norm() < 1e-12 {
            Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        } else {
            Rotation3::rotation_between(&Vector3::z(), &d).unwrap_or_else(Rotation3::identity)
        };
        let level = Rotation3::from_axis_angle(&Vector3::z_axis(), heading_deg.to_radians());
        Self::from_c_block_from_ned(tilt * level.transpose())
    }

    /// The block with face `axis` (positive if `positive`) up, at heading 0 in the sense of
    /// [`Orientation::from_gravity_dir_block`].
    pub fn face_up(axis: BlockAxis, positive: bool) -> Self {
        let up = if positive { axis.unit() } else { -axis.unit() };
        Self::from_gravity_dir_block(&-up, 0.0).unwrap_or_else(|_| Self::z_up_x_north())
    }

    /// C_b←n.
    pub fn c_block_from_ned(&self) -> Rotation3<f64> {
        self.c_block_from_ned
    }

    /// The gravity direction in the block frame, C_b←n·(0, 0, 1) (unit, pointing down).
    pub fn gravity_dir_block(&self) -> Vector3<f64> {
        self.c_block_from_ned * Vector3::z()
    }

    /// The largest component-wise difference from `other`'s matrix.
    pub fn max_difference(&self, other: &Orientation) -> f64 {
        (self.c_block_from_ned.matrix() - other.c_block_from_ned.matrix()).amax()
    }

    /// For the operator: which face is up and where a horizontal block axis points, e.g.
    /// "+Z up, X north", "−X up, Y east", "tilted, up = (+0.707, +0.707, +0.000) in block
    /// axes, Z at heading 45.0°".
    pub fn describe(&self) -> String {
        let up = -self.gravity_dir_block();
        let i = up.iamax();
        let face = if (up[i].abs() - 1.0).abs() < 1e-6 {
            format!("{}{} up", sign(up[i]), BlockAxis::ALL[i].name())
        } else {
            format!(
                "tilted, up = ({:+.3}, {:+.3}, {:+.3}) in block axes",
                up.x, up.y, up.z
            )
        };
        // The most horizontal axis (the first of equals) and its heading in NED.
        let j = up.iamin();
        let ned = self.c_block_from_ned.transpose() * BlockAxis::ALL[j].unit();
        let heading_deg = ned.y.atan2(ned.x).to_degrees().rem_euclid(360.0);
        format!(
            "{face}, {} {}",
            BlockAxis::ALL[j].name(),
            compass(heading_deg)
        )
    }
}

fn sign(x: f64) -> &'static str {
    if x < 0.0 { "−" } else { "+" }
}

fn compass(heading_deg: f64) -> String {
    const NAMES: [&str; 8] = [
        "north",
        "north-east",
        "east",
        "south-east",
        "south",
        "south-west",
        "west",
        "north-west",
    ];
    let k = (heading_deg / 45.0).round();
    if (heading_deg - k * 45.0).abs() < 1e-3 {
        NAMES[(k as usize) % 8].to_owned()
    } else {
        format!("at heading {heading_deg:.1}°")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_angles_round_trip_and_rest_is_roll_180() {
        let rest = Orientation::z_up_x_north();
        let (r, p, y) = rest.euler_zyx_deg();
        let back = Orientation::from_euler_zyx_deg(r, p, y).unwrap();
        assert!(back.max_difference(&rest) < 1e-12);
        assert!(
            (r.abs() - 180.0).abs() < 1e-9 && p.abs() < 1e-9,
            "{r} {p} {y}"
        );
        let o = Orientation::from_euler_zyx_deg(10.0, -20.0, 30.0).unwrap();
        let (r, p, y) = o.euler_zyx_deg();
        assert!((r - 10.0).abs() < 1e-9 && (p + 20.0).abs() < 1e-9 && (y - 30.0).abs() < 1e-9);
        // Yaw 90°: X east; north is along −Y of the FRD block.
        let east = Orientation::from_euler_zyx_deg(0.0, 0.0, 90.0).unwrap();
        let north = east.c_block_from_ned() * Vector3::x();
        assert!((north - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        assert!(Orientation::from_euler_zyx_deg(f64::NAN, 0.0, 0.0).is_err());
    }

    #[test]
    fn faces_and_descriptions() {
        assert_eq!(Orientation::z_up_x_north().describe(), "+Z up, X north");
        assert!(
            Orientation::face_up(BlockAxis::Z, true).max_difference(&Orientation::z_up_x_north())
                < 1e-12
        );
        let x_up = Orientation::face_up(BlockAxis::X, true);
        assert!((x_up.gravity_dir_block() + Vector3::x()).norm() < 1e-12);
        assert!(
            x_up.describe().starts_with("+X up, Y "),
            "{}",
            x_up.describe()
        );
        let y_down = Orientation::face_up(BlockAxis::Y, false);
        assert!(
            y_down.describe().starts_with("−Y up, X "),
            "{}",
            y_down.describe()
        );
        let tilted =
            Orientation::from_gravity_dir_block(&Vector3::new(1.0, 1.0, 0.0), 0.0).unwrap();
        assert!(
            tilted.describe().starts_with("tilted"),
            "{}",
            tilted.describe()
        );
        assert!(
            Orientation::from_rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]).is_err()
        );
        assert!(
            Orientation::from_rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]).is_err()
        );
    }
}
