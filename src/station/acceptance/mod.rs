//! Procedure `acceptance` (docs/acceptance.md): the block tested as a user will use it. The
//! block streams its compensated outputs (protocol v2, computed by the block with the model
//! in its NVM) at static positions and table rates no fit used; each point's mean minus the
//! known input (local gravity; table rate plus the Earth rate) is a residual with its
//! uncertainty, judged against the product specification of `[acceptance]`.
//!
//! Before measuring, the model in the block is read back and compared with the device's
//! current stored sets: a model built from other sets (stale) or whose contents differ from
//! its sets (corrupted) is a reason for refusal on its own, named as such, and the points are
//! measured anyway so the record shows what the block does.
//!
//! Uncertainty of a residual, per axis: u² = u_mean² + J·C·Jᵀ — the mean's (scatter of the
//! compensated output over the dwell) and the model's (J the row of the set's design matrix
//! at the true input, as for a verification residual, `procedures::sensor::segments`; to
//! first order a compensated output errs by −(δS·a + δb) and −(δM·ω + δb + δG·a)). C is the
//! stored covariance less the channel calibration's share: the sets were fitted on readings
//! corrected with the channel set the block applies, so its errors cancel in the output. With
//! a thermal set the block replaces parameters with p(T), whose share is in [`thermal_u`].
//!
//! With `acceptance.temperatures_c` and a chamber, every point is measured again at each of
//! those temperatures after a soak (`[thermal]`'s criteria, `thermal_run::soak_at`); the
//! chamber is stopped at the end.

mod check;
mod points;
mod thermal_u;

use nalgebra::{DMatrix, DVector, Vector3};
use strapcal_drivers::board::capability;
use strapcal_drivers::chamber::Chamber;
use strapcal_drivers::nvm::decode;
use strapcal_drivers::nvm::transfer::read_active_image;
use strapcal_drivers::rig::Rig;
use strapcal_drivers::{Board, OutputMode};
use strapcal_procedures::sensor::segments::{
    SegmentAccumulator, SegmentMean, true_rate_rad_per_s, true_specific_force_m_per_s2,
};
use strapcal_procedures::verdict::{Limits, Measurement, Verdict, decide};

use super::acquire::BoardContext;
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::Config;
use crate::storage::Store;

use points::{Point, plan};

/// g in m/s² per mg (the conventional 9.80665 m/s²).
const MPS2_PER_MG: f64 = 9.80665e-3;
/// rad/s per °/h.
const RAD_S_PER_DEG_H: f64 = std::f64::consts::PI / 180.0 / 3600.0;

/// What an acceptance run found.
#[derive(Debug, Clone, PartialEq)]
pub struct AcceptanceOutput {
    /// Every check passed.
    pub accepted: bool,
    /// Why not (empty when accepted).
    pub reasons: Vec<String>,
    /// Points measured.
    pub points: usize,
    /// Residuals judged (every axis of every point; each is a stored measurement).
    pub residuals: usize,
}

/// One point's compensated outputs: the mean, whether a frame flagged saturation, and the
/// block's accelerometer and gyro temperatures over it (°C, NaN: not in the model).
type PointMean = (SegmentMean, bool, [f64; 2]);

/// Procedure `acceptance`: needs a rig (and a chamber for `acceptance.temperatures_c`);
/// flashes the current model first when asked.
pub(super) async fn procedure(
    board: &mut dyn Board,
    rig: Option<&mut dyn Rig>,
    chamber: Option<&mut dyn Chamber>,
    ctx: &BoardContext,
    job: &super::Job<'_>,
    log: &mut RunLog,
) -> anyhow::Result<Result<super::Produced, RunError>> {
    let Some(rig) = rig else {
        return Ok(Err(RunError::BadData {
            step: "rig".into(),
            message: "procedure acceptance needs a rig to move the block (--rig prompt | \
                      serial:PATH, or a simulated block, which brings its own)"
                .into(),
        }));
    };
    if job.run.flash_model {
        let serial = &ctx.identity.serial;
        let written = super::model_write::write_current_model(
            board,
            &ctx.identity,
            job.config,
            job.store,
            serial,
            Some(job.run_id),
        )
        .await?;
        match written {
            Some(w) if w.active => log.event("model", None, "model_written", w.message),
            Some(w) => {
                return Ok(Err(RunError::BadData {
                    step: "model".into(),
                    message: w.message,
                }));
            }
            None => {}
        }
    }
    let out = run_acceptance(
        board,
        ctx,
        (rig, chamber),
        job.config,
        job.store,
        job.progress,
        log,
    )
    .await;
    Ok(out.and_then(|out| {
        if out.accepted {
            Ok(super::Produced::Acceptance(out))
        } else {
            Err(RunError::NotAccepted(out.reasons.join("; ")))
        }
    }))
}

/// Runs the acceptance on a v2 board whose NVM holds a model, with the rig and the chamber
/// (if any) of `fixtures`.
pub(super) async fn run_acceptance(
    board: &mut dyn Board,
    ctx: &BoardContext,
    fixtures: (&mut dyn Rig, Option<&mut dyn Chamber>),
    config: &Config,
    store: &Store,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<AcceptanceOutput, RunError> {
    const STEP: &str = "model";
    let identity = &ctx.identity;
    if !(identity.has_capability(capability::MODEL_IMAGE)
        && identity.has_capability(capability::COMPENSATED_OUTPUT))
    {
        return Err(RunError::BadData {
            step: STEP.into(),
            message: format!(
                "procedure acceptance needs a board that keeps its model and streams \
                 compensated outputs (protocol v2); {} speaks version {}",
                board.describe(),
                identity.protocol_version
            ),
        });
    }
    let board_error = |step: &'static str| move |e| RunError::board(step)(e);
    let image = read_active_image(board)
        .await
        .map_err(board_error("read model"))?
        .ok_or_else(|| RunError::BadData {
            step: STEP.into(),
            message: "the block has no model in its NVM: calibrate it (`--procedure full`) or \
                      flash one (`strapcal nvm SERIAL -o FILE`)"
                .into(),
        })?;
    let in_block = decode(&image).map_err(|e| RunError::BadData {
        step: STEP.into(),
        message: format!("the block's model does not decode: {e}"),
    })?;
    let mut reasons = check::model_against_store(&in_block, store, config, &identity.serial)
        .await
        .map_err(|e| RunError::BadData {
            step: STEP.into(),
            message: e.to_string(),
        })?;
    for r in &reasons {
        log.event(STEP, None, "model_check", r.clone());
    }
    let sets = check::sets(store, &identity.serial, config).await?;
    let s = &config.station.sensors;
    let a = &config.station.acceptance;
    let points = plan(a).map_err(|message| RunError::BadData {
        step: "plan".into(),
        message,
    })?;
    let (rig, chamber) = fixtures;
    if !a.temperatures_c.is_empty() && chamber.is_none() {
        return Err(RunError::BadData {
            step: "chamber".into(),
            message: format!(
                "acceptance.temperatures_c = {:?} needs a temperature chamber (--chamber sim | \
                 serial:PATH | prompt; a simulated block brings one)",
                a.temperatures_c
            ),
        });
    }
    let mut rounds = vec![(
        String::new(),
        compensated_round(board, ctx, rig, config, &points, "", progress).await?,
    )];
    // A chamber the configuration does not use is left as it is (not stopped).
    if let Some(chamber) = chamber.filter(|_| !a.temperatures_c.is_empty()) {
        let measured =
            at_temperatures(board, ctx, rig, chamber, config, &points, progress, log).await;
        let describe = chamber.describe();
        match chamber.stop().await {
            Ok(()) => log.event("chamber", None, "chamber", format!("{describe}: stopped")),
            Err(e) => log.event(
                "chamber",
                None,
                "chamber",
                format!("{describe}: stop failed: {e}"),
            ),
        }
        rounds.extend(measured?);
    }
    let site = s.site();
    let g = s.gravity();
    let mut out = AcceptanceOutput {
        accepted: false,
        reasons: Vec::new(),
        points: points.len() * rounds.len(),
        residuals: 0,
    };
    let judged = rounds.iter().flat_map(|(suffix, means)| {
        points
            .iter()
            .zip(means)
            .map(move |(point, mean)| (format!("{}{suffix}", point.name), point, mean))
    });
    for (name, point, (mean, saturated, t_c)) in judged {
        if *saturated {
            reasons.push(format!("{name}: a channel saturated"));
        }
        let f_true = true_specific_force_m_per_s2(&point.spec, g);
        let w_true = true_rate_rad_per_s(&point.spec, &site);
        let u_mean_f = mean.u_specific_force_m_per_s2();
        let u_mean_w = mean.u_rate_rad_per_s();
        let checks = [
            (
                "accel",
                mean.mean_specific_force_m_per_s2 - f_true,
                u_mean_f,
                sets.accel_u(&f_true, *t_c),
                a.accel_bias_limit_mg
                    + a.accel_scale_limit_ppm * 1e-6 * f_true.norm() / MPS2_PER_MG,
                1.0 / MPS2_PER_MG,
                "mg",
            ),
            (
                "gyro",
                mean.mean_rate_rad_per_s - w_true,
                u_mean_w,
                sets.gyro_u(&w_true, &f_true, *t_c),
                a.gyro_bias_limit_deg_h
                    + a.gyro_scale_limit_ppm * 1e-6 * w_true.norm() / RAD_S_PER_DEG_H,
                1.0 / RAD_S_PER_DEG_H,
                "°/h",
            ),
        ];
        for (triad, residual, u_mean, u_model, limit, scale, unit) in checks {
            for (i, axis) in ["x", "y", "z"].iter().enumerate() {
                let u = (u_mean[i].powi(2) + u_model[i].powi(2)).sqrt();
                let value = residual[i] * scale;
                let limits = Limits::symmetric(limit);
                let verdict = decide(value, u * scale, limits, a.coverage_k);
                out.residuals += 1;
                let m = Measurement {
                    step: format!("acceptance: {name}"),
                    channel: None,
                    name: format!("{triad}_{axis}_residual"),
                    value,
                    unit: unit.into(),
                    u: u * scale,
                    limits: Some(limits),
                    verdict: Some(verdict),
                };
                log.measurement(&m, &[]);
                if verdict != Verdict::Pass {
                    reasons.push(format!(
                        "{triad}_{axis} at {name}: {value:+.4} {unit} ± {:.4} (k = {}) {} ±{limit:.4} {unit}",
                        u * scale,
                        a.coverage_k,
                        if verdict == Verdict::Fail {
                            "outside"
                        } else {
                            "not shown inside (marginal)"
                        }
                    ));
                }
            }
        }
    }
    out.accepted = reasons.is_empty();
    out.reasons = reasons;
    log.event(
        "acceptance",
        None,
        if out.accepted {
            "accepted"
        } else {
            "not_accepted"
        },
        if out.accepted {
            format!(
                "accepted: {} points, {} residuals within the specification",
                out.points, out.residuals
            )
        } else {
            format!("not accepted: {}", out.reasons.join("; "))
        },
    );
    Ok(out)
}

/// The points measured with the board in compensated output, raw output restored after.
async fn compensated_round(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    config: &Config,
    points: &[Point],
    suffix: &str,
    progress: &dyn Progress,
) -> Result<Vec<PointMean>, RunError> {
    let set_output = |e| RunError::board("set output")(e);
    board
        .set_output(OutputMode::Compensated)
        .await
        .map_err(set_output)?;
    let measured = measure(board, ctx, rig, config, points, suffix, progress).await;
    let restored = board.set_output(OutputMode::Raw).await;
    let means = measured?;
    restored.map_err(set_output)?;
    Ok(means)
}

/// At each of `acceptance.temperatures_c`: a soak (raw output), then every point again.
#[allow(clippy::too_many_arguments)]
async fn at_temperatures(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    chamber: &mut dyn Chamber,
    config: &Config,
    points: &[Point],
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<Vec<(String, Vec<PointMean>)>, RunError> {
    let channels = super::thermal_run::MonitorChannels::new(ctx, config)?;
    let mut rounds = Vec::new();
    for &t_c in &config.station.acceptance.temperatures_c {
        let soaked =
            super::thermal_run::soak_at(board, ctx, chamber, config, t_c, &channels, progress, log)
                .await?;
        let suffix = format!(" at {t_c} °C");
        log.event(
            &format!("acceptance{suffix}"),
            None,
            "soaked",
            format!(
                "block at {:.2} °C after {:.0} s",
                soaked.block_c, soaked.soak_s
            ),
        );
        let means = compensated_round(board, ctx, rig, config, points, &suffix, progress).await?;
        rounds.push((suffix, means));
    }
    Ok(rounds)
}

/// Moves to each point, streams the compensated outputs and averages them; per point the
/// mean, whether any frame flagged saturation, and the mean block temperatures.
async fn measure(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    config: &Config,
    points: &[Point],
    suffix: &str,
    progress: &dyn Progress,
) -> Result<Vec<PointMean>, RunError> {
    let s = &config.station.sensors;
    let rate_hz = f64::from(s.sample_rate_hz);
    let mut out = Vec::with_capacity(points.len());
    let describe = rig.describe();
    for point in points {
        let name = format!("{}{suffix}", point.name);
        if ctx.cancel.is_cancelled() {
            return Err(RunError::Interrupted {
                step: name,
                reason: ctx.cancel.reason(),
            });
        }
        progress.begin(&name, n_samples(point, s) as u64);
        let rig_error = |e| RunError::Rig {
            step: name.clone(),
            rig: describe.clone(),
            source: e,
        };
        rig.position(&point.orientation).await.map_err(rig_error)?;
        if let Some(rate) = &point.rate {
            rig.rotate(rate).await.map_err(rig_error)?;
        }
        let n = match &point.rate {
            Some(rate) => s.rate_samples(rate.rate_rad_s.to_degrees()),
            None => s.dwell_samples(),
        };
        let board_error = |e| RunError::board("acceptance stream")(e);
        board
            .configure(s.sample_rate_hz, ctx.identity.all_channels_mask())
            .await
            .map_err(board_error)?;
        board.start_stream().await.map_err(board_error)?;
        let mut acc =
            SegmentAccumulator::for_segment(&point.spec, rate_hz, s.dwell_samples() as u64);
        let mut saturated = false;
        let mut t_sum = [0.0f64; 2];
        let mut frames = Vec::with_capacity(4096);
        let mut seen = 0usize;
        let wanted = s.settle_samples + n;
        while seen < wanted {
            frames.clear();
            board
                .read_compensated(&mut frames, wanted - seen)
                .await
                .map_err(board_error)?;
            progress.advance(frames.len() as u64);
            for f in &frames {
                if seen >= s.settle_samples {
                    let v = |x: [f32; 3]| {
                        Vector3::new(f64::from(x[0]), f64::from(x[1]), f64::from(x[2]))
                    };
                    acc.push(&v(f.accel_mps2), &v(f.rate_rad_s));
                    saturated |=
                        f.status & strapcal_drivers::nvm::CompensationStatus::SATURATED != 0;
                    for (sum, t) in t_sum.iter_mut().zip(f.temperature_c) {
                        *sum += f64::from(t);
                    }
                }
                seen += 1;
            }
        }
        board.stop_stream().await.map_err(board_error)?;
        if point.rate.is_some() {
            rig.stop().await.map_err(rig_error)?;
        }
        let mut mean = acc.finish(point.spec).map_err(|e| RunError::Sensor {
            step: name.clone(),
            source: e,
        })?;
        let t_c = t_sum.map(|sum| sum / n.max(1) as f64);
        if let Some(rate) = &point.rate {
            mean.u_turns_rate_rad_per_s =
                strapcal_procedures::sensor::segments::whole_turns_u_rad_per_s(
                    &rate.rate_vector_block_rad_s(),
                    &s.site(),
                    mean.samples,
                    rate_hz,
                    s.rate_turns,
                    s.table_rate_u_ppm * 1e-6,
                );
        }
        out.push((mean, saturated, t_c));
    }
    Ok(out)
}

/// Frames a point takes, settling included.
fn n_samples(point: &Point, s: &crate::config::SensorsConfig) -> usize {
    s.settle_samples
        + match &point.rate {
            Some(rate) => s.rate_samples(rate.rate_rad_s.to_degrees()),
            None => s.dwell_samples(),
        }
}

/// √(J·C·Jᵀ) per axis for a design row `row(i)` over a covariance `c` (rows).
fn prediction_u(c: &[Vec<f64>], row: impl Fn(usize, &mut DVector<f64>)) -> Vector3<f64> {
    let p = c.len();
    if p == 0 || c.iter().any(|r| r.len() != p) {
        return Vector3::zeros();
    }
    let cov = DMatrix::from_fn(p, p, |i, j| c[i][j]);
    Vector3::from_fn(|i, _| {
        let mut j = DVector::zeros(p);
        row(i, &mut j);
        (j.transpose() * &cov * &j)[(0, 0)].max(0.0).sqrt()
    })
}
