//! The input checks of `strapcal fit`: physical plausibility of every segment and of the
//! fit's χ² (the math in `procedures::sensor::plausibility`), the degrees of freedom that
//! `--noise residuals` needs, and fit errors told by segment id and line instead of by an
//! index into an observation list.
//!
//! Implausible input is refused unless `--force`, which prints every finding as a warning
//! on stderr and fits anyway.

use std::path::Path;

use anyhow::bail;
use strapcal_procedures::sensor::plausibility::{
    self, Implausible, MIN_DOF_RESIDUAL_NOISE, check_chi_squared, check_rate,
    check_static_specific_force,
};
use strapcal_procedures::sensor::segments::{SegmentMean, true_rate_rad_per_s};
use strapcal_procedures::sensor::{NoiseSource, SensorError, SensorModel, Site};

use crate::sensor_csv::SegmentLines;

/// The segments of a file, averaged, with their lines.
pub(super) struct Segments<'a> {
    /// The segment means, in file order.
    pub means: &'a [SegmentMean],
    /// Their lines, in the same order.
    pub lines: &'a [SegmentLines],
}

impl Segments<'_> {
    /// "segment 13 (lines 40–439)" of the `i`-th segment.
    pub fn name(&self, i: usize) -> String {
        let lines = self
            .lines
            .get(i)
            .map_or(String::new(), |l| format!(" ({l})"));
        format!("segment {}{lines}", self.means[i].spec.id)
    }

    /// Every static segment whose specific force is implausible at gravity `g_mps2`.
    pub fn accel_findings(&self, g_mps2: f64, model: &SensorModel) -> Vec<String> {
        (0..self.means.len())
            .filter(|&i| self.means[i].spec.is_static())
            .filter_map(|i| {
                let m = &self.means[i];
                check_static_specific_force(
                    &m.mean_specific_force_m_per_s2,
                    &m.u_specific_force_m_per_s2(),
                    &m.spec.down_block(),
                    g_mps2,
                    &model.accel,
                )
                .err()
                .map(|e| format!("{}: {e}", self.name(i)))
            })
            .collect()
    }

    /// Every segment whose mean rate is implausible at `site`.
    pub fn gyro_findings(&self, site: &Site, g_mps2: f64, model: &SensorModel) -> Vec<String> {
        (0..self.means.len())
            .filter_map(|i| {
                let m = &self.means[i];
                check_rate(
                    &m.mean_rate_rad_per_s,
                    &m.u_rate_rad_per_s(),
                    &true_rate_rad_per_s(&m.spec, site),
                    !m.spec.is_static(),
                    g_mps2,
                    &model.gyro,
                )
                .err()
                .map(|e| format!("{}: {e}", self.name(i)))
            })
            .collect()
    }

    /// A fit error, with an observation index (`what` #k) replaced by the segment it came
    /// from: `observations[kind]` lists the indices into `means` of each observation list.
    pub fn locate(&self, error: &SensorError, observations: &[(&str, &[usize])]) -> String {
        let (what, index, detail) = match error {
            SensorError::NonFinite {
                what,
                index,
                quantity,
            } => (*what, *index, format!("non-finite {quantity}")),
            SensorError::InvalidObservation {
                what,
                index,
                quantity,
                reason,
            } => (*what, *index, format!("invalid {quantity}: {reason}")),
            other => return other.to_string(),
        };
        match observations
            .iter()
            .find(|(kind, _)| *kind == what)
            .and_then(|(_, list)| list.get(index))
        {
            Some(&i) => format!("{} ({what}): {detail}", self.name(i)),
            None => error.to_string(),
        }
    }
}

/// The χ² finding of a fit with the noise as given, if any; `hint` names likely causes.
pub(super) fn chi_squared_finding(
    chi_squared: &nalgebra::Vector3<f64>,
    dof: usize,
    noise: NoiseSource,
    triad: &str,
    hint: &str,
) -> Option<String> {
    if noise != NoiseSource::Given {
        return None;
    }
    check_chi_squared(chi_squared, dof)
        .err()
        .map(|e: Implausible| format!("{triad} fit: {e}: {hint}"))
}

/// `--noise residuals` with fewer than [`MIN_DOF_RESIDUAL_NOISE`] degrees of freedom is an
/// error (not overridden by `--force`).
pub(super) fn check_residual_noise(
    path: &Path,
    noise: NoiseSource,
    dof: usize,
    triad: &str,
) -> anyhow::Result<()> {
    if noise == NoiseSource::Residuals && !plausibility::residual_noise_allowed(dof) {
        bail!(
            "{}: --noise residuals needs at least {MIN_DOF_RESIDUAL_NOISE} degrees of freedom \
             per axis, the {triad} fit has {dof} (the k = 2 intervals would cover well under \
             95 %): add fit positions or use --noise given",
            path.display()
        );
    }
    Ok(())
}

/// Refuses `findings` (naming the file), or with `force` prints them as warnings.
pub(super) fn settle(path: &Path, findings: &[String], force: bool) -> anyhow::Result<()> {
    if findings.is_empty() {
        return Ok(());
    }
    if force {
        for f in findings {
            eprintln!(
                "strapcal: warning: {}: {f} (fitted anyway: --force)",
                path.display()
            );
        }
        return Ok(());
    }
    const SHOWN: usize = 6;
    let mut text = format!(
        "{}: {} implausible input(s), refused (--force fits anyway):",
        path.display(),
        findings.len()
    );
    for f in findings.iter().take(SHOWN) {
        text.push_str("\n  ");
        text.push_str(f);
    }
    if findings.len() > SHOWN {
        text.push_str(&format!("\n  … and {} more", findings.len() - SHOWN));
    }
    bail!(text)
}
