//! The noise characterization run on one board: one recording of the zero input (or the
//! resting sensors), then the Allan analysis of every channel (`procedures::allan`).
//!
//! The samples go straight into one cumulative-sum builder per channel; the raw codes are
//! kept (4 bytes a sample) only to be stored with the run for `strapcal export --samples`.

use strapcal_drivers::{Board, InputSource};
use strapcal_procedures::allan::{AllanPlan, SumsBuilder, analyze_sums, plan_from_allan};
use strapcal_procedures::plan::CyclePlan;

use super::acquire::{BoardContext, Stream, stream};
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::{Config, NoiseInput};
use crate::storage::{NoiseChannelRecord, RunEvent};

const STEP: &str = "noise";

/// One raw recording: which input, how long, what to keep.
#[derive(Debug, Clone)]
pub struct Recording<'a> {
    /// Step name for messages and progress.
    pub step: &'a str,
    /// Input to switch to.
    pub input: InputSource,
    /// Sample rate the board is configured at, Hz.
    pub rate_hz: f64,
    /// Samples discarded after the switch.
    pub settle: usize,
    /// Samples recorded.
    pub samples: usize,
    /// Keep the raw codes (for storage) besides the cumulative sums.
    pub keep_codes: bool,
    /// Largest tolerated fraction of lost samples.
    pub max_lost_fraction: f64,
}

/// Records `what` on an already configured board: per channel the cumulative sums of the
/// volts and, if asked, the raw codes. The stream is stopped again on every path.
pub async fn record(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Recording<'_>,
    progress: &dyn Progress,
) -> Result<(Vec<SumsBuilder>, Vec<Vec<i32>>), RunError> {
    let step = what.step;
    let width = ctx.channels.len();
    let mut builders = (0..width)
        .map(|i| SumsBuilder::new(what.rate_hz, i))
        .collect::<Result<Vec<_>, _>>()
        .map_err(RunError::procedure(step))?;
    builders.iter_mut().for_each(|b| b.reserve(what.samples));
    let keep = if what.keep_codes { what.samples } else { 0 };
    let mut codes: Vec<Vec<i32>> = (0..width).map(|_| Vec::with_capacity(keep)).collect();
    let spec = Stream {
        step,
        input: what.input,
        settle: what.settle,
        samples: what.samples,
        max_lost_fraction: what.max_lost_fraction,
    };
    stream(board, ctx, &spec, progress, &mut |raw, volts| {
        for (i, (&code, &v)) in raw.iter().zip(volts).enumerate() {
            builders[i].push(v).map_err(RunError::procedure(step))?;
            if what.keep_codes {
                codes[i].push(code);
            }
        }
        Ok(())
    })
    .await?;
    Ok((builders, codes))
}

/// Records and analyses the noise of `board`'s channels; `log` collects what happened.
pub async fn run_noise(
    board: &mut dyn Board,
    ctx: &BoardContext,
    config: &Config,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<Vec<NoiseChannelRecord>, RunError> {
    let n = &config.station.noise;
    let (input, input_name) = match n.input {
        NoiseInput::Zero => (InputSource::Zero, "zero"),
        NoiseInput::Sensor => (InputSource::Sensor, "sensor"),
    };
    board
        .configure(n.sample_rate_hz, ctx.mask)
        .await
        .map_err(RunError::board(STEP))?;
    let what = Recording {
        step: STEP,
        input,
        rate_hz: f64::from(n.sample_rate_hz),
        settle: n.settle_samples,
        samples: n.samples(),
        keep_codes: true,
        max_lost_fraction: config.station.channels.max_lost_fraction,
    };
    let (builders, codes) = record(board, ctx, &what, progress).await?;

    let volts_per_code = ctx.identity.volts_per_code();
    let mut out = Vec::with_capacity(ctx.channels.len());
    for (i, (builder, codes)) in builders.into_iter().zip(codes).enumerate() {
        let sums = builder.finish().map_err(RunError::procedure(STEP))?;
        let noise = analyze_sums(&sums, "V", n.confidence);
        let summary = noise.terms.as_ref().map_or_else(
            || "too short for noise terms".to_owned(),
            |t| {
                t.named()
                    .iter()
                    .filter_map(|(s, term)| {
                        term.map(|x| {
                            let ns = if x.significant { "" } else { " (n.s.)" };
                            format!("{s} = {:.3e} ± {:.1e} {}{ns}", x.value, x.u, x.unit)
                        })
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        );
        log.events.push(RunEvent::new(
            STEP,
            Some(ctx.names[i].clone()),
            "noise",
            format!(
                "{} samples at {} Hz ({input_name} input): {summary}",
                noise.samples, n.sample_rate_hz
            ),
        ));
        out.push(NoiseChannelRecord {
            channel_index: ctx.channels[i] as u32,
            channel: ctx.names[i].clone(),
            input: input_name.into(),
            volts_per_code,
            codes,
            noise,
        });
    }
    Ok(out)
}

/// The Allan pilot of the channel calibration (`channels.allan_pilot_s` > 0): records the
/// zero input, fits the IEEE 952 model per channel and plans with
/// [`plan_from_allan`]. M is the smallest of the channels' cut cycle lengths; N the
/// largest count any channel needs at that M. Returns the plan and M.
pub async fn allan_cycle_plan(
    board: &mut dyn Board,
    ctx: &BoardContext,
    config: &Config,
    progress: &dyn Progress,
) -> Result<(CyclePlan, usize), RunError> {
    const PILOT: &str = "allan pilot";
    let c = &config.station.channels;
    let rate_hz = f64::from(c.sample_rate_hz);
    let what = Recording {
        step: PILOT,
        input: InputSource::Zero,
        rate_hz,
        settle: c.settle_samples,
        samples: (c.allan_pilot_s * rate_hz).round() as usize,
        keep_codes: false,
        max_lost_fraction: c.max_lost_fraction,
    };
    let (builders, _) = record(board, ctx, &what, progress).await?;
    let cfg = config.cycle_plan();
    let mut terms = Vec::with_capacity(builders.len());
    for (i, b) in builders.into_iter().enumerate() {
        let sums = b.finish().map_err(RunError::procedure(PILOT))?;
        terms.push(
            analyze_sums(&sums, "V", 0.95)
                .terms
                .ok_or_else(|| RunError::BadData {
                    step: PILOT.into(),
                    message: format!(
                        "channel {}: recording too short for an Allan fit",
                        ctx.names[i]
                    ),
                })?,
        );
    }
    let plans = |m: usize| -> Result<Vec<AllanPlan>, RunError> {
        terms
            .iter()
            .map(|t| plan_from_allan(t, rate_hz, m, &cfg).map_err(RunError::procedure(PILOT)))
            .collect()
    };
    let m = plans(c.samples_per_cycle)?
        .iter()
        .map(|p| p.samples_per_cycle)
        .min()
        .unwrap_or(c.samples_per_cycle);
    let at_m = plans(m)?;
    let (limiting_channel, cycles) = at_m
        .iter()
        .enumerate()
        .map(|(i, p)| (i, p.cycles))
        .max_by_key(|&(i, n)| (n, std::cmp::Reverse(i)))
        .unwrap_or((0, cfg.min_cycles));
    // Everyone runs N = max; recompute each channel's prediction at that N.
    let predicted: Vec<AllanPlan> = terms
        .iter()
        .map(|t| {
            let fixed = strapcal_procedures::CyclePlanConfig {
                min_cycles: cycles,
                max_cycles: cycles,
                ..cfg
            };
            plan_from_allan(t, rate_hz, m, &fixed).map_err(RunError::procedure(PILOT))
        })
        .collect::<Result<_, _>>()?;
    Ok((
        CyclePlan {
            cycles,
            cycle_sd_v: predicted.iter().map(|p| p.cycle_adev).collect(),
            predicted_offset_u_v: predicted.iter().map(|p| p.predicted_u).collect(),
            limiting_channel,
            target_reached: predicted.iter().all(|p| p.target_reached),
        },
        m,
    ))
}
