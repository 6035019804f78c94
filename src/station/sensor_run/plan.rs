//! The plan of a sensor run: fit positions, tilted verification positions, rate segments,
//! each a [`Step`] with its segment, rig orientation and table rate.

use nalgebra::Vector3;
use strapcal_drivers::rig::{Orientation, RateCommand};
use strapcal_procedures::sensor::segments::{SegmentSpec, SegmentUse};
use strapcal_procedures::sensor::{
    orientation_from_gravity_dir, rate_table_segments, six_positions, twelve_positions,
    twenty_four_positions,
};

use crate::config::SensorsConfig;
use crate::station::error::RunError;

use super::SensorScope;

/// One step of the plan.
#[derive(Debug, Clone)]
pub(super) struct Step {
    pub(super) name: String,
    pub(super) spec: SegmentSpec,
    pub(super) orientation: Orientation,
    pub(super) rate: Option<RateCommand>,
}

/// The tilted verification positions: gravity along the body diagonals (±1, ±1, ±1)/√3.
pub(super) fn diagonal_directions() -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(8);
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            for sz in [-1.0, 1.0] {
                out.push(Vector3::new(sx, sy, sz).normalize());
            }
        }
    }
    out
}

pub(super) fn plan(s: &SensorsConfig, scope: SensorScope) -> Result<Vec<Step>, RunError> {
    const STEP: &str = "plan";
    let bad = |e: strapcal_drivers::Error| RunError::BadData {
        step: STEP.into(),
        message: e.to_string(),
    };
    let sensor = |e: strapcal_procedures::sensor::SensorError| RunError::BadData {
        step: STEP.into(),
        message: e.to_string(),
    };
    let positions = match s.positions {
        12 => twelve_positions(),
        24 => twenty_four_positions(),
        _ => six_positions(),
    };
    let mut steps = Vec::new();
    let mut push = |name: String, use_, c, rate: Option<RateCommand>| -> Result<(), RunError> {
        let orientation = Orientation::from_c_block_from_ned(c).map_err(bad)?;
        steps.push(Step {
            spec: SegmentSpec {
                id: 0,
                use_,
                c_block_from_ned: c,
                table_rate_block_rad_per_s: rate
                    .map_or_else(Vector3::zeros, |r| r.rate_vector_block_rad_s()),
            },
            name,
            orientation,
            rate,
        });
        Ok(())
    };
    for (i, c) in positions.into_iter().enumerate() {
        let o = Orientation::from_c_block_from_ned(c).map_err(bad)?;
        push(
            format!("position {} ({})", i + 1, o.describe()),
            SegmentUse::Fit,
            c,
            None,
        )?;
    }
    for (i, d) in diagonal_directions()
        .into_iter()
        .take(s.verify_positions)
        .enumerate()
    {
        let c = orientation_from_gravity_dir(&d, 0.0).map_err(sensor)?;
        let o = Orientation::from_c_block_from_ned(c).map_err(bad)?;
        push(
            format!("verify position {} ({})", i + 1, o.describe()),
            SegmentUse::Verify,
            c,
            None,
        )?;
    }
    if scope.gyro() {
        let to_rad = |r: &Vec<f64>| r.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
        for (use_, rates) in [
            (SegmentUse::Fit, to_rad(&s.rates_deg_s)),
            (SegmentUse::Verify, to_rad(&s.verify_rates_deg_s)),
        ] {
            for seg in rate_table_segments(&rates) {
                let c =
                    orientation_from_gravity_dir(&seg.gravity_dir_block, 0.0).map_err(sensor)?;
                let rate =
                    RateCommand::from_rate_vector_block_rad_s(&seg.table_rate_block_rad_per_s)
                        .map_err(bad)?;
                let prefix = if use_ == SegmentUse::Fit {
                    "rate"
                } else {
                    "verify rate"
                };
                push(
                    format!(
                        "{prefix} {:+.1} °/s about {}",
                        rate.rate_rad_s.to_degrees(),
                        rate.axis.name()
                    ),
                    use_,
                    c,
                    Some(rate),
                )?;
            }
        }
    }
    if s.palindrome {
        let back: Vec<Step> = steps
            .iter()
            .rev()
            .map(|st| Step {
                name: format!("{} (return)", st.name),
                ..st.clone()
            })
            .collect();
        steps.extend(back);
    }
    for (i, step) in steps.iter_mut().enumerate() {
        step.spec.id = i as u32;
    }
    Ok(steps)
}
