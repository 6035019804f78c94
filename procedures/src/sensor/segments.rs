//! Recorded segments: the samples of one static position or one rate-table segment, reduced
//! to the averaged observations the fits take, and the verification residuals at segments
//! that were kept out of the fit.
//!
//! A segment is what the block did while it was recorded: its orientation C_b←n and, on a
//! rate table, the table's rate vector (block frame, relative to the Earth; zero when static).
//! Every sample carries the six sensor readings in SI units, block frame: specific force
//! f (m/s², accelerometers x, y, z) and angular rate ω (rad/s, gyros x, y, z).
//!
//! # Averaging
//!
//! Per axis the mean over the segment's n samples and the standard uncertainty of the mean
//! u = s/√n from the sample standard deviation s. This assumes white noise over the segment
//! (the A-30 / DNG-15 at dwell times of seconds, method notes §1); a segment much longer than
//! the Allan minimum of the sensors would need the Allan deviation at τ = dwell instead.
//!
//! # Verification (method notes §2, applied to positions not used in the fit)
//!
//! At a verification segment the fitted model predicts the reading; the residual is
//! r = f_meas − (S·a + b) (accelerometers) or ω_meas − (M·ω + b + G·a) (gyros), with the
//! uncertainty u_r² = u_mean² + J·C·Jᵀ, J the row of the design matrix for that axis and C
//! the fit's parameter covariance (the prediction is a linear function of the parameters).

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::accel::{AccelEstimate, AccelObservation};
use super::earth::Site;
use super::gyro::{GSensitivityModel, GyroEstimate, GyroRateObservation, GyroStaticObservation};
pub use super::turning::whole_turns_u_rad_per_s;
use super::turning::{Scatter, SinusoidFit};
use super::{SensorError, check_finite};
use crate::stats::RunningStats;

/// Whether a segment feeds the fit or only checks it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentUse {
    /// Used in the least-squares fit.
    Fit,
    /// Kept out of the fit; re-measured with the fitted coefficients applied.
    Verify,
}

impl SegmentUse {
    /// "fit" or "verify".
    pub fn as_str(self) -> &'static str {
        match self {
            SegmentUse::Fit => "fit",
            SegmentUse::Verify => "verify",
        }
    }

    /// Parses "fit" or "verify".
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "fit" => Some(SegmentUse::Fit),
            "verify" => Some(SegmentUse::Verify),
            _ => None,
        }
    }
}

/// What the block did during one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentSpec {
    /// Segment number, unique within a run (also the CSV's `segment` column).
    pub id: u32,
    /// Fit or verification.
    pub use_: SegmentUse,
    /// Orientation C_b←n (for a rate segment: the orientation the table started from; only
    /// its gravity direction matters then).
    pub c_block_from_ned: Rotation3<f64>,
    /// Table rate, block frame, rad/s, relative to the Earth; zero for a static segment.
    pub table_rate_block_rad_per_s: Vector3<f64>,
}

impl SegmentSpec {
    /// True if the table does not turn.
    pub fn is_static(&self) -> bool {
        self.table_rate_block_rad_per_s == Vector3::zeros()
    }

    /// Gravity direction in the block frame, C_b←n·(0, 0, 1) (unit, points down).
    pub fn down_block(&self) -> Vector3<f64> {
        self.c_block_from_ned * Vector3::z()
    }

    /// North in the block frame, C_b←n·(1, 0, 0) (unit).
    pub fn north_block(&self) -> Vector3<f64> {
        self.c_block_from_ned * Vector3::x()
    }

    /// The orientation from the down and north directions in the block frame (the CSV's
    /// columns): C_b←n has columns north, east = down × north, down. The two must be unit
    /// vectors (within 1e-6) and orthogonal (within 1e-6).
    pub fn orientation_from_down_north(
        down_block: &Vector3<f64>,
        north_block: &Vector3<f64>,
        index: usize,
    ) -> Result<Rotation3<f64>, SensorError> {
        const WHAT: &str = "segment";
        super::check_unit(down_block, WHAT, index, "down direction")?;
        super::check_unit(north_block, WHAT, index, "north direction")?;
        if down_block.dot(north_block).abs() > 1e-6 {
            return Err(SensorError::InvalidObservation {
                what: WHAT,
                index,
                quantity: "north direction",
                reason: "must be orthogonal to the down direction",
            });
        }
        // Re-orthonormalise (Gram–Schmidt) so the result is a rotation to rounding.
        let down = down_block.normalize();
        let north = (north_block - down * down.dot(north_block)).normalize();
        let east = down.cross(&north);
        let m = nalgebra::Matrix3::from_columns(&[north, east, down]);
        Ok(Rotation3::from_matrix_unchecked(m))
    }
}

/// Running statistics of one segment's samples, six axes: f x, y, z then ω x, y, z; on a
/// rate segment also the fit of the expected sinusoid ([`super::turning`]).
#[derive(Debug, Clone, Default)]
pub struct SegmentAccumulator {
    stats: [RunningStats; 6],
    turning: Option<SinusoidFit>,
}

impl SegmentAccumulator {
    /// An empty accumulator for a static segment.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty accumulator for `spec` sampled at `sample_rate_hz`: a rate segment also
    /// fits the sinusoid at the table rate (table angle |ω|/f_s per sample), its scatter
    /// taken within windows of `window_samples` (the static dwell, [`super::turning`]).
    pub fn for_segment(spec: &SegmentSpec, sample_rate_hz: f64, window_samples: u64) -> Self {
        let rate = spec.table_rate_block_rad_per_s.norm();
        Self {
            stats: Default::default(),
            turning: (!spec.is_static() && rate.is_finite() && sample_rate_hz > 0.0)
                .then(|| SinusoidFit::new(rate / sample_rate_hz, window_samples)),
        }
    }

    /// Adds one sample: specific force (m/s²) and angular rate (rad/s), block frame.
    pub fn push(&mut self, f_m_per_s2: &Vector3<f64>, w_rad_per_s: &Vector3<f64>) {
        for i in 0..3 {
            self.stats[i].push(f_m_per_s2[i]);
            self.stats[3 + i].push(w_rad_per_s[i]);
        }
        if let Some(fit) = &mut self.turning {
            fit.push(&[
                f_m_per_s2.x,
                f_m_per_s2.y,
                f_m_per_s2.z,
                w_rad_per_s.x,
                w_rad_per_s.y,
                w_rad_per_s.z,
            ]);
        }
    }

    /// The per-axis scatter the motion test judges: the raw sample variance of a static
    /// segment; on a rate segment the residual after the constant and the sinusoid at the
    /// table rate within windows ([`super::turning`]), or the raw variance if
    /// that fit is degenerate (too few samples, too little angle swept).
    pub fn scatter(&self) -> [Scatter; 6] {
        self.turning
            .as_ref()
            .and_then(SinusoidFit::residual_scatter)
            .unwrap_or_else(|| std::array::from_fn(|k| Scatter::of(&self.stats[k])))
    }

    /// Samples so far.
    pub fn count(&self) -> u64 {
        self.stats[0].count()
    }

    /// The raw per-axis statistics (means; the motion test takes [`Self::scatter`]).
    pub fn stats(&self) -> &[RunningStats; 6] {
        &self.stats
    }

    /// The segment's averages. Errors: fewer than 2 samples, or a non-finite mean.
    pub fn finish(&self, spec: SegmentSpec) -> Result<SegmentMean, SensorError> {
        let n = self.count();
        if n < 2 {
            return Err(SensorError::TooFewObservations {
                what: "segment samples",
                got: n as usize,
                need: 2,
            });
        }
        let v = |o: usize, f: &dyn Fn(&RunningStats) -> f64| {
            Vector3::from_fn(|i, _| f(&self.stats[o + i]))
        };
        // On a rate segment the per-sample scatter is the residual one: the sinusoid of the
        // turning Earth rate is signal that averages out over whole revolutions.
        let scatter = self.scatter();
        let sd = |o: usize| Vector3::from_fn(|i, _| scatter[o + i].variance.max(0.0).sqrt());
        let out = SegmentMean {
            spec,
            samples: n,
            mean_specific_force_m_per_s2: v(0, &RunningStats::mean),
            sd_specific_force_m_per_s2: sd(0),
            mean_rate_rad_per_s: v(3, &RunningStats::mean),
            sd_rate_rad_per_s: sd(3),
            u_floor_specific_force_m_per_s2: Vector3::zeros(),
            u_floor_rate_rad_per_s: Vector3::zeros(),
            u_turns_rate_rad_per_s: Vector3::zeros(),
        };
        check_finite(
            &out.mean_specific_force_m_per_s2,
            "segment",
            spec.id as usize,
            "mean specific force",
        )?;
        check_finite(
            &out.mean_rate_rad_per_s,
            "segment",
            spec.id as usize,
            "mean rate",
        )?;
        Ok(out)
    }
}

/// One segment, averaged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentMean {
    /// What the block did.
    pub spec: SegmentSpec,
    /// Samples averaged.
    pub samples: u64,
    /// Mean specific force, m/s².
    pub mean_specific_force_m_per_s2: Vector3<f64>,
    /// Per-sample standard deviation of the specific force, m/s².
    pub sd_specific_force_m_per_s2: Vector3<f64>,
    /// Mean angular rate, rad/s.
    pub mean_rate_rad_per_s: Vector3<f64>,
    /// Per-sample standard deviation of the angular rate, rad/s.
    pub sd_rate_rad_per_s: Vector3<f64>,
    /// Lowest standard uncertainty of the mean specific force, m/s² (0: white noise only);
    /// set from the Allan deviation when the noise is not white ([`allan_floor`]).
    pub u_floor_specific_force_m_per_s2: Vector3<f64>,
    /// Lowest standard uncertainty of the mean rate, rad/s (0: white noise only).
    pub u_floor_rate_rad_per_s: Vector3<f64>,
    /// On a rate segment, the standard uncertainty the assumption of whole revolutions adds
    /// to the mean rate, rad/s, in quadrature ([`whole_turns_u_rad_per_s`]); 0 if static.
    pub u_turns_rate_rad_per_s: Vector3<f64>,
}

impl SegmentMean {
    /// Standard uncertainty of the mean specific force, max(s/√n, floor), m/s².
    pub fn u_specific_force_m_per_s2(&self) -> Vector3<f64> {
        (self.sd_specific_force_m_per_s2 / (self.samples as f64).sqrt())
            .sup(&self.u_floor_specific_force_m_per_s2)
    }

    /// Standard uncertainty of the mean rate, √(max(s/√n, floor)² + u_turns²), rad/s.
    pub fn u_rate_rad_per_s(&self) -> Vector3<f64> {
        let u = (self.sd_rate_rad_per_s / (self.samples as f64).sqrt())
            .sup(&self.u_floor_rate_rad_per_s);
        u.zip_map(&self.u_turns_rate_rad_per_s, |a, b| a.hypot(b))
    }
}

/// The uncertainty floor of a segment mean from a fitted Allan model (method notes §1,
/// IEEE Std 952): the largest model Allan deviation over τ from the dwell to the run's span,
/// `adev(τ)` evaluated at both ends (σ_A(τ) of the power-law model has one minimum, so its
/// largest value on an interval is at an end).
///
/// For white noise this is σ_A(dwell) = σ/√n, the white value. For a random walk or a rate
/// ramp the segment means of one run wander with the bias over the whole span, not just
/// within a dwell; σ_A(span) is the scale of that wander (for a random walk K,
/// σ_A²(T) = K²T/3, the order of the walk's variance about its mean over T). It treats the
/// segments as independent, which a wandering bias is not, so it is a documented heuristic,
/// not the exact covariance.
pub fn allan_floor(adev: impl Fn(f64) -> f64, dwell_s: f64, span_s: f64) -> f64 {
    adev(dwell_s).max(adev(span_s.max(dwell_s)))
}

/// Accelerometer observations: the static segments of `use_`.
pub fn accel_observations(segments: &[SegmentMean], use_: SegmentUse) -> Vec<AccelObservation> {
    segments
        .iter()
        .filter(|s| s.spec.use_ == use_ && s.spec.is_static())
        .map(|s| AccelObservation {
            gravity_dir_block: s.spec.down_block(),
            mean_specific_force_m_per_s2: s.mean_specific_force_m_per_s2,
            u_mean_m_per_s2: s.u_specific_force_m_per_s2(),
        })
        .collect()
}

/// Gyro observations of `use_`: the static segments and the rate segments.
pub fn gyro_observations(
    segments: &[SegmentMean],
    use_: SegmentUse,
) -> (Vec<GyroStaticObservation>, Vec<GyroRateObservation>) {
    let mut statics = Vec::new();
    let mut rates = Vec::new();
    for s in segments.iter().filter(|s| s.spec.use_ == use_) {
        if s.spec.is_static() {
            statics.push(GyroStaticObservation {
                c_block_from_ned: s.spec.c_block_from_ned,
                mean_rate_rad_per_s: s.mean_rate_rad_per_s,
                u_mean_rad_per_s: s.u_rate_rad_per_s(),
            });
        } else {
            rates.push(GyroRateObservation {
                table_rate_block_rad_per_s: s.spec.table_rate_block_rad_per_s,
                gravity_dir_block: s.spec.down_block(),
                mean_rate_rad_per_s: s.mean_rate_rad_per_s,
                u_mean_rad_per_s: s.u_rate_rad_per_s(),
            });
        }
    }
    (statics, rates)
}

/// A verification residual of one segment and sensor triad, per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residual {
    /// The segment.
    pub segment: u32,
    /// Measured − predicted, per axis (m/s² or rad/s).
    pub value: Vector3<f64>,
    /// Its standard uncertainty, per axis (mean and prediction combined).
    pub u: Vector3<f64>,
}

/// The true specific force during a segment, m/s²: −g·down static; on a rate table only its
/// component along the table axis survives whole revolutions (the axis is vertical).
pub fn true_specific_force_m_per_s2(spec: &SegmentSpec, g_m_per_s2: f64) -> Vector3<f64> {
    let a = -g_m_per_s2 * spec.down_block();
    let rate = spec.table_rate_block_rad_per_s;
    if spec.is_static() {
        a
    } else {
        let e = rate.normalize();
        e * a.dot(&e)
    }
}

/// The true angular rate during a segment, rad/s: the Earth rate projected into the block
/// frame when static; table rate + the Earth rate's component along the (vertical) table
/// axis on a rate table (the horizontal part averages out over whole revolutions).
pub fn true_rate_rad_per_s(spec: &SegmentSpec, site: &Site) -> Vector3<f64> {
    let earth = site.earth_rate_block_rad_per_s(&spec.c_block_from_ned);
    let rate = spec.table_rate_block_rad_per_s;
    if spec.is_static() {
        earth
    } else {
        let e = rate.normalize();
        rate + e * earth.dot(&e)
    }
}

/// Accelerometer residual at a static segment (normally a verification segment).
pub fn accel_residual(est: &AccelEstimate, segment: &SegmentMean, g_m_per_s2: f64) -> Residual {
    let a = true_specific_force_m_per_s2(&segment.spec, g_m_per_s2);
    let predicted = est.predict_m_per_s2(&a);
    let u_mean = segment.u_specific_force_m_per_s2();
    let p = est.parameters.len();
    let u = Vector3::from_fn(|i, _| {
        // Row i of the design matrix over the full parameter vector (module docs of accel).
        let mut j = nalgebra::DVector::zeros(p);
        for k in 0..3 {
            j[3 * i + k] = a[k];
        }
        j[9 + i] = 1.0;
        if let Some(perp) = est.perpendicular_axis
            && p >= 15
        {
            j[12 + i] = a[i] * a[perp[i]];
        }
        let var_pred = (j.transpose() * &est.covariance * &j)[(0, 0)];
        (u_mean[i] * u_mean[i] + var_pred.max(0.0)).sqrt()
    });
    Residual {
        segment: segment.spec.id,
        value: segment.mean_specific_force_m_per_s2 - predicted,
        u,
    }
}

/// Gyro residual at a segment (static or rate), with the Earth rate of `site` and the true
/// specific force for gravity `g_m_per_s2`.
pub fn gyro_residual(
    est: &GyroEstimate,
    segment: &SegmentMean,
    site: &Site,
    g_m_per_s2: f64,
) -> Residual {
    let w = true_rate_rad_per_s(&segment.spec, site);
    let a = true_specific_force_m_per_s2(&segment.spec, g_m_per_s2);
    let predicted = est.scale_misalignment * w
        + est.bias_rad_per_s
        + est.g_sensitivity_rad_per_s_per_m_per_s2 * a;
    let u_mean = segment.u_rate_rad_per_s();
    let p = est.parameters.len();
    let u = Vector3::from_fn(|i, _| {
        let mut j = nalgebra::DVector::zeros(p);
        for k in 0..3 {
            j[3 * i + k] = w[k];
        }
        j[9 + i] = 1.0;
        match est.g_sensitivity_model {
            GSensitivityModel::Full => {
                for k in 0..3 {
                    j[12 + 3 * i + k] = a[k];
                }
            }
            GSensitivityModel::PerAxis => j[12 + i] = a[i],
        }
        let var_pred = (j.transpose() * &est.covariance * &j)[(0, 0)];
        (u_mean[i] * u_mean[i] + var_pred.max(0.0)).sqrt()
    });
    Residual {
        segment: segment.spec.id,
        value: segment.mean_rate_rad_per_s - predicted,
        u,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::{
        AccelFitConfig, AccelModel, GyroFitConfig, NoiseSource, fit_accelerometers, fit_gyros,
        rate_table_segments, six_positions,
    };

    fn mean(spec: SegmentSpec, f: Vector3<f64>, w: Vector3<f64>, u: f64) -> SegmentMean {
        SegmentMean {
            spec,
            samples: 100,
            mean_specific_force_m_per_s2: f,
            sd_specific_force_m_per_s2: Vector3::repeat(u * 10.0),
            mean_rate_rad_per_s: w,
            sd_rate_rad_per_s: Vector3::repeat(u * 10.0),
            u_floor_specific_force_m_per_s2: Vector3::zeros(),
            u_floor_rate_rad_per_s: Vector3::zeros(),
            u_turns_rate_rad_per_s: Vector3::zeros(),
        }
    }

    #[test]
    fn orientation_round_trips_through_down_and_north() {
        for (i, c) in crate::sensor::twenty_four_positions().iter().enumerate() {
            let spec = SegmentSpec {
                id: i as u32,
                use_: SegmentUse::Fit,
                c_block_from_ned: *c,
                table_rate_block_rad_per_s: Vector3::zeros(),
            };
            let back = SegmentSpec::orientation_from_down_north(
                &spec.down_block(),
                &spec.north_block(),
                i,
            )
            .unwrap();
            assert!((back.matrix() - c.matrix()).norm() < 1e-12, "position {i}");
        }
        let err =
            SegmentSpec::orientation_from_down_north(&Vector3::z(), &Vector3::z(), 3).unwrap_err();
        assert!(err.to_string().contains("segment #3"), "{err}");
        assert!(err.to_string().contains("orthogonal"), "{err}");
    }

    #[test]
    fn exact_data_fits_exactly_and_verifies_with_zero_residuals() {
        let site = Site::default();
        let g = site.gravity_m_per_s2().unwrap();
        let s = nalgebra::Matrix3::new(
            1.0001, 2e-4, -3e-4, 1e-4, 0.9999, 5e-4, -2e-4, 1e-4, 1.00005,
        );
        let b = Vector3::new(0.01, -0.02, 0.005);
        let m = nalgebra::Matrix3::new(1.05, 1e-3, 0.0, -1e-3, 0.97, 2e-4, 0.0, 3e-4, 1.01);
        let bg = Vector3::new(1e-5, -2e-5, 3e-6);
        let gs = nalgebra::Matrix3::from_diagonal(&Vector3::new(1e-6, -2e-6, 5e-7));
        let mut segs = Vec::new();
        let mut push = |c: Rotation3<f64>, rate: Vector3<f64>, use_| {
            let spec = SegmentSpec {
                id: segs.len() as u32,
                use_,
                c_block_from_ned: c,
                table_rate_block_rad_per_s: rate,
            };
            let a = true_specific_force_m_per_s2(&spec, g);
            let w = true_rate_rad_per_s(&spec, &site);
            segs.push(mean(spec, s * a + b, m * w + bg + gs * a, 1e-5));
        };
        for c in six_positions() {
            push(c, Vector3::zeros(), SegmentUse::Fit);
        }
        for r in rate_table_segments(&[0.2, 0.5]) {
            let c = crate::sensor::orientation_from_gravity_dir(&r.gravity_dir_block, 0.0).unwrap();
            push(c, r.table_rate_block_rad_per_s, SegmentUse::Fit);
        }
        let tilted =
            crate::sensor::orientation_from_gravity_dir(&Vector3::repeat(1.0).normalize(), 0.3)
                .unwrap();
        push(tilted, Vector3::zeros(), SegmentUse::Verify);

        let acc = fit_accelerometers(
            &accel_observations(&segs, SegmentUse::Fit),
            &AccelFitConfig {
                gravity_m_per_s2: g,
                model: AccelModel::Linear,
                noise: NoiseSource::Given,
            },
        )
        .unwrap();
        assert!((acc.scale_misalignment - s).norm() < 1e-9);
        let (st, ra) = gyro_observations(&segs, SegmentUse::Fit);
        assert_eq!((st.len(), ra.len()), (6, 12));
        let gy = fit_gyros(
            &st,
            &ra,
            &GyroFitConfig {
                site,
                g_sensitivity: GSensitivityModel::Full,
                noise: NoiseSource::Given,
            },
        )
        .unwrap();
        assert!((gy.scale_misalignment - m).norm() < 1e-9);
        assert!((gy.bias_rad_per_s - bg).norm() < 1e-12);

        let verify = segs.last().unwrap();
        let r = accel_residual(&acc, verify, g);
        assert!(r.value.norm() < 1e-9, "{:?}", r.value);
        // The prediction uncertainty adds to the mean's 1e-5.
        assert!(r.u.iter().all(|&u| u > 1e-5 && u < 1e-4), "{:?}", r.u);
        let r = gyro_residual(&gy, verify, &site, g);
        assert!(r.value.norm() < 1e-12, "{:?}", r.value);
        // A wrong reading shows up in the residual one for one.
        let mut off = *verify;
        off.mean_specific_force_m_per_s2.x += 1e-3;
        let r = accel_residual(&acc, &off, g);
        assert!((r.value.x - 1e-3).abs() < 1e-9);
    }

    #[test]
    fn accumulator_averages_and_refuses_too_few_samples() {
        let spec = SegmentSpec {
            id: 7,
            use_: SegmentUse::Fit,
            c_block_from_ned: six_positions()[0],
            table_rate_block_rad_per_s: Vector3::zeros(),
        };
        let mut acc = SegmentAccumulator::new();
        acc.push(&Vector3::new(1.0, 2.0, 3.0), &Vector3::new(0.1, 0.2, 0.3));
        assert!(acc.finish(spec).is_err());
        acc.push(&Vector3::new(3.0, 2.0, 3.0), &Vector3::new(0.3, 0.2, 0.3));
        let m = acc.finish(spec).unwrap();
        assert_eq!(m.samples, 2);
        assert!((m.mean_specific_force_m_per_s2.x - 2.0).abs() < 1e-12);
        assert!((m.u_specific_force_m_per_s2().x - 1.0).abs() < 1e-12);
        assert!((m.mean_rate_rad_per_s.z - 0.3).abs() < 1e-12);
    }
}
