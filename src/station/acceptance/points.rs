//! Where the acceptance tests the block: static positions with gravity along (1, 2, 2)/3 and
//! its signed permutations at a heading of `[acceptance] heading_deg` (no face, edge or body
//! diagonal: none of them is a fit or verification position), and table rates of
//! `[acceptance] rates_deg_s` about ±X, ±Y, ±Z (none a fit rate).

use nalgebra::Vector3;
use strapcal_drivers::rig::{Orientation, RateCommand};
use strapcal_procedures::sensor::segments::{SegmentSpec, SegmentUse};
use strapcal_procedures::sensor::{orientation_from_gravity_dir, rate_table_segments};

use crate::config::AcceptanceConfig;

/// One test point.
#[derive(Debug, Clone)]
pub(super) struct Point {
    pub(super) name: String,
    pub(super) spec: SegmentSpec,
    pub(super) orientation: Orientation,
    pub(super) rate: Option<RateCommand>,
}

/// The twelve static directions, spread so that any first few cover all octants' signs.
fn directions() -> Vec<Vector3<f64>> {
    let perms = [[1.0, 2.0, 2.0], [2.0, 1.0, 2.0], [2.0, 2.0, 1.0]];
    let signs = [
        [1.0, 1.0, -1.0],
        [-1.0, -1.0, 1.0],
        [1.0, -1.0, 1.0],
        [-1.0, 1.0, -1.0],
    ];
    (0..12)
        .map(|k| {
            let p = perms[k % 3];
            let s = signs[(k + k / 3) % 4];
            Vector3::new(p[0] * s[0], p[1] * s[1], p[2] * s[2]) / 3.0
        })
        .collect()
}

/// The plan: `positions` static points, then the rate points.
pub(super) fn plan(a: &AcceptanceConfig) -> Result<Vec<Point>, String> {
    let mut out = Vec::new();
    let heading = a.heading_deg.to_radians();
    for d in directions().into_iter().take(a.positions) {
        let c = orientation_from_gravity_dir(&d, heading).map_err(|e| e.to_string())?;
        let orientation = Orientation::from_c_block_from_ned(c).map_err(|e| e.to_string())?;
        out.push(Point {
            name: format!(
                "position g ∥ ({:+.0}, {:+.0}, {:+.0})/3",
                d.x * 3.0,
                d.y * 3.0,
                d.z * 3.0
            ),
            spec: SegmentSpec {
                id: out.len() as u32,
                use_: SegmentUse::Verify,
                c_block_from_ned: c,
                table_rate_block_rad_per_s: Vector3::zeros(),
            },
            orientation,
            rate: None,
        });
    }
    let rates: Vec<f64> = a.rates_deg_s.iter().map(|r| r.to_radians()).collect();
    for seg in rate_table_segments(&rates) {
        let c =
            orientation_from_gravity_dir(&seg.gravity_dir_block, 0.0).map_err(|e| e.to_string())?;
        let orientation = Orientation::from_c_block_from_ned(c).map_err(|e| e.to_string())?;
        let rate = RateCommand::from_rate_vector_block_rad_s(&seg.table_rate_block_rad_per_s)
            .map_err(|e| e.to_string())?;
        out.push(Point {
            name: format!(
                "rate {:+.1} °/s about {}",
                rate.rate_rad_s.to_degrees(),
                rate.axis.name()
            ),
            spec: SegmentSpec {
                id: out.len() as u32,
                use_: SegmentUse::Verify,
                c_block_from_ned: c,
                table_rate_block_rad_per_s: seg.table_rate_block_rad_per_s,
            },
            orientation,
            rate: Some(rate),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_static_point_is_a_face_edge_or_diagonal() {
        let d = directions();
        assert_eq!(d.len(), 12);
        for v in &d {
            assert!((v.norm() - 1.0).abs() < 1e-12);
            let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
            a.sort_by(f64::total_cmp);
            // Faces (0,0,1), edges (0,1,1)/√2, diagonals (1,1,1)/√3 all have equal nonzero
            // components; these have 1/3, 2/3, 2/3.
            assert!((a[0] - 1.0 / 3.0).abs() < 1e-12 && (a[2] - 2.0 / 3.0).abs() < 1e-12);
        }
        // The first six reach every sign of every axis.
        for axis in 0..3 {
            assert!(d[..6].iter().any(|v| v[axis] > 0.0) && d[..6].iter().any(|v| v[axis] < 0.0));
        }
    }
}
