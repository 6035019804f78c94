//! The sensor-level procedures on one board (issue 4; method notes §1, §2): the rig moves the
//! block through static positions and table rates, every step is recorded on the six sensor
//! channels, checked (saturation, wrong face up, motion) and averaged; then the
//! accelerometer and gyro models are fitted (`procedures::sensor`), verified at positions and
//! rates kept out of the fit, and judged against the block model's datasheet limits.
//!
//! Readings: a sample's nominal volts v are corrected with the channel's offset and gain
//! from the channel calibration, then scaled to SI with the nominal sensor scale:
//! f = (v − o)/g · g_unit/(V/g) (m/s²), ω = (v − o)/g · (π/180)/(V/(°/s)) (rad/s). The
//! channel coefficients' uncertainty is added to the fits' covariance
//! (`procedures::sensor::channel_errors`).
//!
//! Static detection: after all steps are recorded, the per-sample noise of each axis is
//! taken as the median of its standard deviations over the static steps (robust to a
//! minority of disturbed steps); a step whose scatter exceeds it by the χ² test of
//! `procedures::sensor::stillness` is repeated (the rig moves there again), up to
//! `sensors.max_repeats` times, each repeat recorded as an event. On a rate step the scatter
//! tested is the residual after the expected signal, a constant and the turning horizontal
//! Earth rate, a sinusoid at the commanded table rate (`procedures::sensor::turning`): the raw
//! scatter of a turning table is the Earth rate, not motion.
//!
//! Rate steps record `sensors.rate_turns` whole revolutions at the commanded rate (the number
//! of samples from the rate and the sample rate, not the table's angle readout, which the
//! rig protocol cannot tie to a sample); what that assumption can be off by (rounding to a
//! sample, `sensors.table_rate_u_ppm`) is in each rate segment's uncertainty
//! (`procedures::sensor::segments::whole_turns_u_rad_per_s`).

mod plan;
mod record;

use nalgebra::Vector3;
use strapcal_drivers::Board;
use strapcal_drivers::rig::Rig;
use strapcal_procedures::allan::NoiseTerms;
use strapcal_procedures::sensor::channel_errors::{add_to_accel, add_to_gyro};
use strapcal_procedures::sensor::segments::{
    Residual, SegmentMean, SegmentUse, accel_observations, accel_residual, allan_floor,
    gyro_observations, gyro_residual, whole_turns_u_rad_per_s,
};
use strapcal_procedures::sensor::stillness::{Stillness, StillnessConfig, detect_motion};
use strapcal_procedures::sensor::{
    AccelEstimate, AccelFitConfig, GyroEstimate, GyroFitConfig, NoiseSource, accel_measurements,
    fit_accelerometers, fit_gyros, gyro_measurements,
};
use strapcal_procedures::stats::median;
use strapcal_procedures::verdict::{Limits, Measurement, Verdict, decide};

use super::acquire::BoardContext;
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::Config;
use crate::storage::{
    AccelerometerEstimateView, ChannelCoefficientRecord, GyroEstimateView, ResidualView,
};

use plan::plan;
use record::{allan_pilot, check_face, record_step, sensor_channels};

/// Whether a sensor run's estimates are judged against the block model's datasheet limits.
///
/// The datasheet limits (bias, scale factor, misalignment) hold at the reference
/// temperature: a thermal run records the estimates at every other setpoint but judges only
/// there. Verification residuals are judged unless [`Datasheet::RecordAll`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Datasheet {
    /// A value outside the datasheet limits fails the run.
    Judge,
    /// The measurements are recorded with their verdicts; none fails the run.
    RecordOnly,
    /// Neither the datasheet limits nor the verification limits fail the run, both are
    /// recorded with their verdicts: a window of the thermal ramp method, through which the
    /// block's temperature bends in a way no single-temperature verification limit foresees
    /// (its held-out windows are its verification).
    RecordAll,
}

/// Which sensors a run calibrates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorScope {
    /// Accelerometers: static positions only.
    Accelerometers,
    /// Gyros: static positions (bias, g-sensitivity) and rates (scale, misalignment).
    Gyros,
    /// Both, from one set of steps.
    Both,
}

impl SensorScope {
    fn accel(self) -> bool {
        matches!(self, Self::Accelerometers | Self::Both)
    }
    fn gyro(self) -> bool {
        matches!(self, Self::Gyros | Self::Both)
    }
}

/// One recorded segment: what the block did, its samples (f x, y, z in m/s², then
/// ω x, y, z in rad/s, block frame) and per sample the nominal volts of the two temperature
/// channels (`temperature_v`, empty when the board lacks either) — the rows of
/// `strapcal export --samples`.
pub use crate::sensor_csv::SegmentRecording as RecordedSegment;

/// What a passed sensor run produced.
#[derive(Debug, Clone)]
pub struct SensorRunOutput {
    /// The accelerometer estimate (channel uncertainty included), if calibrated.
    pub accel: Option<AccelEstimate>,
    /// The gyro estimate, if calibrated.
    pub gyro: Option<GyroEstimate>,
    /// The accelerometer set as stored.
    pub accel_view: Option<AccelerometerEstimateView>,
    /// The gyro set as stored.
    pub gyro_view: Option<GyroEstimateView>,
    /// The averaged segments, in recording order (the kept attempt of each step); the
    /// samples themselves are in the run log ([`RunLog::segments`]).
    pub means: Vec<SegmentMean>,
}

/// Runs the sensor procedure for `scope` on an identified board, with the channel
/// coefficients `channel_set` (from this run's channel calibration or the stored current
/// set), judging the datasheet limits or not (`datasheet`); `log` collects measurements and
/// events either way.
#[allow(clippy::too_many_arguments)]
pub async fn run_sensors(
    board: &mut dyn Board,
    board_ctx: &BoardContext,
    rig: &mut dyn Rig,
    config: &Config,
    channel_set: &[ChannelCoefficientRecord],
    scope: SensorScope,
    datasheet: Datasheet,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<SensorRunOutput, RunError> {
    let s = &config.station.sensors;
    let max_lost = config.station.channels.max_lost_fraction;
    let ch = sensor_channels(board_ctx, config, channel_set)?;
    let steps = plan(s, scope)?;
    board
        .configure(s.sample_rate_hz, ch.ctx.mask)
        .await
        .map_err(RunError::board("sensor configure"))?;
    log.event(
        "sensor plan",
        None,
        "plan",
        format!(
            "{} steps on {} ({} fit positions, {} verify positions, rates {:?} °/s, verify \
             rates {:?} °/s), {} samples per position and {} whole revolution(s) per rate at \
             {} Hz, g = {:.6} m/s², latitude {}°",
            steps.len(),
            rig.describe(),
            s.positions,
            s.verify_positions,
            if scope.gyro() {
                &s.rates_deg_s[..]
            } else {
                &[]
            },
            if scope.gyro() {
                &s.verify_rates_deg_s[..]
            } else {
                &[]
            },
            s.dwell_samples(),
            s.rate_turns,
            s.sample_rate_hz,
            s.gravity(),
            s.latitude_deg
        ),
    );
    let stillness = StillnessConfig {
        significance: s.motion_significance,
        max_tilt_deg: s.max_tilt_deg,
    };
    let g = s.gravity();

    // 0. The Allan pilot (optional): the noise model of every axis at rest.
    let noise_models = if s.allan_pilot_s > 0.0 {
        allan_pilot(board, rig, &ch, &steps[0], s, max_lost, progress, log).await?
    } else {
        Default::default()
    };
    let started = std::time::Instant::now();

    // 1. Record every step; a static one must show the expected face up.
    // The samples go into the log at once, so a run that fails later still stores them.
    let first = log.segments.len();
    let mut recorded = Vec::with_capacity(steps.len());
    for step in &steps {
        let r = record_step(board, rig, &ch, step, s, max_lost, progress).await?;
        log.segments.push(RecordedSegment {
            spec: step.spec,
            samples: r.samples,
            temperature_v: r.temperature_v,
        });
        check_face(&r.acc, step, &stillness)?;
        recorded.push(r.acc);
    }

    // 2. The noise reference: per axis the median standard deviation over static steps, its
    // degrees of freedom those of the pooled variance times 2/π (the efficiency of a median
    // of normal estimates relative to their mean).
    let static_dof: f64 = recorded
        .iter()
        .zip(&steps)
        .filter(|(_, st)| st.spec.is_static())
        .map(|(acc, _)| acc.count().saturating_sub(1) as f64)
        .sum::<f64>()
        * std::f64::consts::FRAC_2_PI;
    let noise_dof = [static_dof; 6];
    let noise_sd: [f64; 6] = std::array::from_fn(|k| {
        let mut sds: Vec<f64> = steps
            .iter()
            .zip(&recorded)
            .filter(|(st, _)| st.spec.is_static())
            .map(|(_, acc)| acc.stats()[k].std_dev())
            .collect();
        median(&mut sds).unwrap_or(0.0)
    });

    // 3. Repeat steps that moved.
    for (i, (step, acc)) in steps.iter().zip(recorded.iter_mut()).enumerate() {
        let mut attempt = 0;
        while let Stillness::Moving {
            axis,
            variance_ratio,
            threshold,
        } = detect_motion(&acc.scatter(), &noise_sd, &noise_dof, &stillness)
        {
            let message = format!(
                "{axis} scatters {variance_ratio:.2}× its noise variance (static up to \
                 {threshold:.2}×): moving"
            );
            if attempt == s.max_repeats {
                return Err(RunError::Moving {
                    step: step.name.clone(),
                    message: format!("{message}, still after {attempt} repeat(s)"),
                });
            }
            attempt += 1;
            log.event(
                &step.name,
                None,
                "motion",
                format!(
                    "{message}; repeating (repeat {attempt} of at most {})",
                    s.max_repeats
                ),
            );
            let again = record_step(board, rig, &ch, step, s, max_lost, progress).await?;
            log.segments[first + i].samples = again.samples;
            log.segments[first + i].temperature_v = again.temperature_v;
            check_face(&again.acc, step, &stillness)?;
            *acc = again.acc;
        }
    }

    // The span the bias had to wander in: board time of the recordings, or the wall time
    // if the rig took longer (moves, prompts).
    let board_s =
        recorded.iter().map(|a| a.count() as f64).sum::<f64>() / f64::from(s.sample_rate_hz);
    let span_s = board_s.max(started.elapsed().as_secs_f64());
    let dwell_s = s.dwell_samples() as f64 / f64::from(s.sample_rate_hz);
    let floors: [f64; 6] = std::array::from_fn(|k| {
        noise_models[k].as_ref().map_or(0.0, |t: &NoiseTerms| {
            allan_floor(|tau| t.model_adev(tau), dwell_s, span_s)
        })
    });
    if noise_models.iter().any(Option::is_some) {
        log.event(
            "allan pilot",
            None,
            "plan",
            format!(
                "segment-mean uncertainty floors over dwell {dwell_s} s … span {span_s:.1} s: \
                 accel {:.3e} {:.3e} {:.3e} m/s², gyro {:.3e} {:.3e} {:.3e} rad/s",
                floors[0], floors[1], floors[2], floors[3], floors[4], floors[5]
            ),
        );
    }
    let mut means = Vec::with_capacity(steps.len());
    for (step, acc) in steps.iter().zip(&recorded) {
        let mut mean = acc.finish(step.spec).map_err(|e| RunError::Sensor {
            step: step.name.clone(),
            source: e,
        })?;
        mean.u_floor_specific_force_m_per_s2 = Vector3::new(floors[0], floors[1], floors[2]);
        mean.u_floor_rate_rad_per_s = Vector3::new(floors[3], floors[4], floors[5]);
        mean.u_turns_rate_rad_per_s = whole_turns_u_rad_per_s(
            &step.spec.table_rate_block_rad_per_s,
            &s.site(),
            mean.samples,
            f64::from(s.sample_rate_hz),
            s.rate_turns,
            s.table_rate_u_ppm * 1e-6,
        );
        means.push(mean);
    }
    let model = s.sensor_model(config.station.verification.coverage_k);
    let k = config.station.verification.coverage_k;
    let mut failures = Vec::new();
    // Verification failures of a run that only records them.
    let mut ignored = Vec::new();
    let mut out = SensorRunOutput {
        accel: None,
        gyro: None,
        accel_view: None,
        gyro_view: None,
        means: means.clone(),
    };

    if scope.accel() {
        const STEP: &str = "accelerometer fit";
        let cfg = AccelFitConfig {
            gravity_m_per_s2: g,
            model: s.accel_model(),
            noise: NoiseSource::Given,
        };
        let mut est = fit_accelerometers(&accel_observations(&means, SegmentUse::Fit), &cfg)
            .map_err(|e| RunError::Sensor {
                step: STEP.into(),
                source: e,
            })?;
        // Residuals before the channel terms: a channel's offset or gain error is in the
        // verification reading as much as in the fit, so it cancels in the residual.
        let residuals: Vec<(SegmentUse, Residual)> = means
            .iter()
            .filter(|m| m.spec.is_static())
            .map(|m| (m.spec.use_, accel_residual(&est, m, g)))
            .collect();
        add_to_accel(&mut est, &ch.accel_uncertainty);
        record_all(
            log,
            &accel_measurements(&est, &model),
            datasheet,
            &mut failures,
        );
        let to_mg = strapcal_procedures::sensor::MG_PER_M_PER_S2;
        let limits = Limits::symmetric(s.verify_accel_limit_mg);
        for (name, r) in judged(&residuals, &steps, s.palindrome) {
            verification(
                log,
                "accelerometer",
                &name,
                &r,
                to_mg,
                "mg",
                limits,
                k,
                if datasheet == Datasheet::RecordAll {
                    &mut ignored
                } else {
                    &mut failures
                },
            );
        }
        out.accel_view = Some(AccelerometerEstimateView::new(
            &est,
            g,
            residuals
                .iter()
                .map(|(u, r)| ResidualView::new(r, *u, "m/s²"))
                .collect(),
        ));
        out.accel = Some(est);
    }
    if scope.gyro() {
        const STEP: &str = "gyro fit";
        let site = s.site();
        let cfg = GyroFitConfig {
            site,
            g_sensitivity: s.g_sensitivity_model(),
            noise: NoiseSource::Given,
        };
        let (statics, rates) = gyro_observations(&means, SegmentUse::Fit);
        let mut est = fit_gyros(&statics, &rates, &cfg).map_err(|e| RunError::Sensor {
            step: STEP.into(),
            source: e,
        })?;
        let residuals: Vec<(SegmentUse, Residual)> = means
            .iter()
            .map(|m| (m.spec.use_, gyro_residual(&est, m, &site, g)))
            .collect();
        add_to_gyro(&mut est, &ch.gyro_uncertainty);
        record_all(
            log,
            &gyro_measurements(&est, &model),
            datasheet,
            &mut failures,
        );
        let to_deg_h = strapcal_procedures::sensor::DEG_PER_H_PER_RAD_PER_S;
        let limits = Limits::symmetric(s.verify_gyro_limit_deg_h);
        for (name, r) in judged(&residuals, &steps, s.palindrome) {
            verification(
                log,
                "gyro",
                &name,
                &r,
                to_deg_h,
                "°/h",
                limits,
                k,
                if datasheet == Datasheet::RecordAll {
                    &mut ignored
                } else {
                    &mut failures
                },
            );
        }
        out.gyro_view = Some(GyroEstimateView::new(
            &est,
            &site,
            residuals
                .iter()
                .map(|(u, r)| ResidualView::new(r, *u, "rad/s"))
                .collect(),
        ));
        out.gyro = Some(est);
    }
    if !failures.is_empty() {
        return Err(RunError::VerificationFailed(format!(
            "outside limits: {}",
            failures.join("; ")
        )));
    }
    Ok(out)
}

/// The verification residuals to judge, with their steps' names: each verify segment's; in
/// a palindrome each forward step's averaged with its return (their mean sits at the run's
/// midpoint, as the estimate does, so a drift through the run cancels in it as in the fit;
/// u the mean of the two u's, the bound for their shared prediction part).
fn judged(
    residuals: &[(SegmentUse, Residual)],
    steps: &[plan::Step],
    palindrome: bool,
) -> Vec<(String, Residual)> {
    let verify = residuals.iter().filter(|(u, _)| *u == SegmentUse::Verify);
    if !palindrome {
        return verify
            .map(|(_, r)| (steps[r.segment as usize].name.clone(), *r))
            .collect();
    }
    let n = steps.len() as u32;
    verify
        .filter(|(_, r)| 2 * r.segment < n)
        .filter_map(|(_, r)| {
            let back = residuals
                .iter()
                .find(|(_, b)| b.segment == n - 1 - r.segment)?;
            Some((
                format!("{} (with its return)", steps[r.segment as usize].name),
                Residual {
                    segment: r.segment,
                    value: 0.5 * (r.value + back.1.value),
                    u: 0.5 * (r.u + back.1.u),
                },
            ))
        })
        .collect()
}

fn record_all(
    log: &mut RunLog,
    measurements: &[Measurement],
    datasheet: Datasheet,
    failures: &mut Vec<String>,
) {
    for m in measurements {
        log.measurement(m, &[]);
        if datasheet == Datasheet::Judge && m.verdict == Some(Verdict::Fail) {
            failures.push(format!(
                "{} = {:.4} {} ± {:.1e}",
                m.name, m.value, m.unit, m.u
            ));
        }
    }
}

/// Records the verification residuals of one segment, per axis, against ±`limits`.
#[allow(clippy::too_many_arguments)]
fn verification(
    log: &mut RunLog,
    triad: &str,
    step: &str,
    r: &Residual,
    scale: f64,
    unit: &str,
    limits: Limits,
    k: f64,
    failures: &mut Vec<String>,
) {
    for (i, axis) in strapcal_procedures::sensor::AXIS_NAMES.iter().enumerate() {
        let value = r.value[i] * scale;
        let u = r.u[i] * scale;
        let m = Measurement {
            step: format!("verify {triad}: {step}"),
            channel: None,
            name: format!(
                "{}_{axis}_residual",
                if triad == "gyro" { "gyro" } else { "accel" }
            ),
            value,
            unit: unit.into(),
            u,
            limits: Some(limits),
            verdict: Some(decide(value, u, limits, k)),
        };
        log.measurement(&m, &[]);
        if m.verdict == Some(Verdict::Fail) {
            failures.push(format!(
                "{} at {step} = {value:.4} {unit} ± {u:.1e}",
                m.name
            ));
        }
    }
}
