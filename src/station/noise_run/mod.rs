//! The noise characterization run on one board: one recording of the zero input (or the
//! resting sensors), then the Allan analysis of every channel (`procedures::allan`).
//!
//! Memory does not grow with `[noise] duration_s`: the raw codes stream to storage in chunks
//! as they arrive ([`recorder`]), then each channel's curves come from one forward pass over
//! its stored chunks ([`analysis`], [`OctavePass`]). A run that fails or aborts keeps its
//! partial recording, unanalysed. The short Allan pilot of the channel calibration keeps its
//! samples in memory, as cumulative sums ([`record`]).

mod analysis;
mod recorder;

use strapcal_drivers::{Board, InputSource};
use strapcal_procedures::allan::{
    AllanPlan, ChannelNoise, OctavePass, SumsBuilder, analyze_sums, plan_from_allan,
};
use strapcal_procedures::plan::CyclePlan;

use super::acquire::{BoardContext, Stream, stream};
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::{Config, NoiseInput};
use crate::storage::{NoiseChannelRecord, NoiseRecordingHeader, RunEvent, Store};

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
    /// Largest tolerated fraction of lost samples.
    pub max_lost_fraction: f64,
}

/// Records `what` on an already configured board into the cumulative sums of the volts of
/// every channel, in memory (the pilot). The stream is stopped again on every path.
pub async fn record(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Recording<'_>,
    progress: &dyn Progress,
) -> Result<Vec<SumsBuilder>, RunError> {
    let step = what.step;
    let mut builders = (0..ctx.channels.len())
        .map(|i| SumsBuilder::new(what.rate_hz, i))
        .collect::<Result<Vec<_>, _>>()
        .map_err(RunError::procedure(step))?;
    builders.iter_mut().for_each(|b| b.reserve(what.samples));
    let spec = Stream {
        step,
        input: what.input,
        settle: what.settle,
        samples: what.samples,
        max_lost_fraction: what.max_lost_fraction,
    };
    stream(board, ctx, &spec, progress, &mut |_, volts| {
        for (builder, &v) in builders.iter_mut().zip(volts) {
            builder.push(v).map_err(RunError::procedure(step))?;
        }
        Ok(())
    })
    .await?;
    Ok(builders)
}

/// The one-line summary of a channel's terms for the run's events.
fn terms_summary(noise: &ChannelNoise) -> String {
    noise.terms.as_ref().map_or_else(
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
    )
}

/// Records and analyses the noise of `board`'s channels into running run `run_id` of
/// `store` (the recording is stored as it arrives; the analysis is returned, to be stored
/// with [`Store::add_noise`]); `log` collects what happened. The outer error is storage
/// failing, the inner one the run's.
pub async fn run_noise(
    board: &mut dyn Board,
    ctx: &BoardContext,
    config: &Config,
    store: &Store,
    run_id: i64,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> anyhow::Result<Result<Vec<NoiseChannelRecord>, RunError>> {
    let n = &config.station.noise;
    let (input, input_name) = match n.input {
        NoiseInput::Zero => (InputSource::Zero, "zero"),
        NoiseInput::Sensor => (InputSource::Sensor, "sensor"),
    };
    let rate_hz = f64::from(n.sample_rate_hz);
    let samples = n.samples();
    // Refuse before recording what could not be analysed.
    let passes = match (0..ctx.channels.len())
        .map(|i| OctavePass::new(samples, rate_hz, i))
        .collect::<Result<Vec<_>, _>>()
    {
        Ok(p) => p,
        Err(e) => return Ok(Err(RunError::procedure(STEP)(e))),
    };
    if let Err(e) = board.configure(n.sample_rate_hz, ctx.mask).await {
        return Ok(Err(RunError::board(STEP)(e)));
    }
    let volts_per_code = ctx.identity.volts_per_code();
    let headers: Vec<NoiseRecordingHeader> = ctx
        .channels
        .iter()
        .zip(&ctx.names)
        .map(|(&index, name)| NoiseRecordingHeader {
            channel_index: index as u32,
            channel: name.clone(),
            input: input_name.into(),
            rate_hz,
            volts_per_code,
        })
        .collect();
    store.begin_noise_recording(run_id, &headers).await?;
    let what = Stream {
        step: STEP,
        input,
        settle: n.settle_samples,
        samples,
        max_lost_fraction: config.station.channels.max_lost_fraction,
    };
    if let Err(e) = recorder::record_to_store(board, ctx, &what, store, run_id, progress).await? {
        return Ok(Err(e));
    }

    let recorded = store.noise_recorded_channels(run_id).await?;
    let mut out = Vec::with_capacity(ctx.channels.len());
    for ((i, channel), pass) in recorded.iter().enumerate().zip(passes) {
        let noise = analysis::analyse(store, run_id, channel, pass, n.confidence, progress).await?;
        log.events.push(RunEvent::new(
            STEP,
            Some(ctx.names[i].clone()),
            "noise",
            format!(
                "{} samples at {} Hz ({input_name} input): {}",
                noise.samples,
                n.sample_rate_hz,
                terms_summary(&noise)
            ),
        ));
        out.push(NoiseChannelRecord {
            channel_index: ctx.channels[i] as u32,
            channel: ctx.names[i].clone(),
            input: input_name.into(),
            volts_per_code,
            noise,
        });
    }
    Ok(Ok(out))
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
        max_lost_fraction: c.max_lost_fraction,
    };
    let builders = record(board, ctx, &what, progress).await?;
    let cfg = config.cycle_plan();
    let mut terms = Vec::with_capacity(builders.len());
    for (i, b) in builders.into_iter().enumerate() {
        let sums = b.finish().map_err(RunError::procedure(PILOT))?;
        let noise = analyze_sums(&sums, "V", 0.95);
        if noise.terms.is_none() {
            return Err(RunError::BadData {
                step: PILOT.into(),
                message: format!(
                    "channel {}: recording too short for an Allan fit",
                    ctx.names[i]
                ),
            });
        }
        terms.push(noise);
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
