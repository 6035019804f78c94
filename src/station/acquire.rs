//! One acquisition: switch the inputs, let them settle, collect N cycles of M samples.
//!
//! Codes become nominal volts here (`v = code · volts_per_code`); saturated codes, samples
//! of the wrong width and excessive link loss stop the step with the channel named.

use strapcal_drivers::{Board, Identity, InputSource, Sample};
use strapcal_procedures::cycles::{CycleAccumulator, StageData};

use super::cancel::Cancel;
use super::error::RunError;
use super::progress::Progress;

/// The board and the channels a run works on.
#[derive(Debug, Clone)]
pub struct BoardContext {
    /// What the board said about itself.
    pub identity: Identity,
    /// Board channel indices being calibrated, ascending.
    pub channels: Vec<usize>,
    /// Their names.
    pub names: Vec<String>,
    /// Their mask.
    pub mask: u32,
    /// Cancelled when the station is asked to stop: every [`stream`] ends at once with
    /// [`RunError::Interrupted`].
    pub cancel: Cancel,
}

/// What to acquire.
#[derive(Debug, Clone)]
pub struct Acquisition<'a> {
    /// Step name for messages and progress (`stage 2 zero`).
    pub step: &'a str,
    /// Input to switch to.
    pub input: InputSource,
    /// Samples discarded after the switch.
    pub settle: usize,
    /// Cycles N.
    pub cycles: usize,
    /// Samples per cycle M.
    pub samples_per_cycle: usize,
    /// Largest tolerated fraction of lost samples.
    pub max_lost_fraction: f64,
}

/// Receives every kept sample of a [`stream`]: raw codes and nominal volts per channel.
pub type SampleSink<'a> = dyn FnMut(&[i32], &[f64]) -> Result<(), RunError> + Send + 'a;

/// One stream: what to switch to, how much to drop and keep, how much loss to tolerate.
#[derive(Debug, Clone, Copy)]
pub struct Stream<'a> {
    /// Step name for messages and progress.
    pub step: &'a str,
    /// Input to switch to.
    pub input: InputSource,
    /// Samples discarded after the switch.
    pub settle: usize,
    /// Samples handed on after the settling ones.
    pub samples: usize,
    /// Largest tolerated fraction of lost samples.
    pub max_lost_fraction: f64,
}

/// Switches the inputs, streams, drops the settling samples and hands every further sample
/// to `each` as raw codes and nominal volts, then stops the stream (on every path).
///
/// A cancelled [`BoardContext::cancel`] ends the step with [`RunError::Interrupted`]: before
/// the inputs are switched, or while waiting for samples (the stream is stopped then).
///
/// Samples of the wrong width, saturated codes (first saturated channel named, with its
/// count) and link loss beyond `max_lost_fraction` end the step with an error.
pub async fn stream(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Stream<'_>,
    progress: &dyn Progress,
    each: &mut SampleSink<'_>,
) -> Result<(), RunError> {
    let step = what.step;
    if ctx.cancel.is_cancelled() {
        return Err(interrupted(ctx, step));
    }
    board
        .set_input(ctx.mask, what.input)
        .await
        .map_err(RunError::board(step))?;
    board.start_stream().await.map_err(RunError::board(step))?;
    let result = collect(board, ctx, what, progress, each).await;
    let stopped = board.stop_stream().await.map_err(RunError::board(step));
    result?;
    stopped
}

/// Runs one acquisition of N cycles of M samples into cycle statistics.
pub async fn acquire(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Acquisition<'_>,
    progress: &dyn Progress,
) -> Result<StageData, RunError> {
    let step = what.step;
    let mut acc = CycleAccumulator::new(ctx.channels.len(), what.samples_per_cycle)
        .map_err(RunError::procedure(step))?;
    let spec = Stream {
        step,
        input: what.input,
        settle: what.settle,
        samples: what.cycles * what.samples_per_cycle,
        max_lost_fraction: what.max_lost_fraction,
    };
    stream(board, ctx, &spec, progress, &mut |_, volts| {
        acc.push(volts).map_err(RunError::procedure(step))
    })
    .await?;
    Ok(acc.finish())
}

async fn collect(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Stream<'_>,
    progress: &dyn Progress,
    each: &mut SampleSink<'_>,
) -> Result<(), RunError> {
    let step = what.step;
    let volts_per_code = ctx.identity.volts_per_code();
    let code_max = ctx.identity.code_max();
    let code_min = -code_max - 1;
    let width = ctx.channels.len();
    let total = what.settle + what.samples;
    progress.begin(step, total as u64);

    let lost_before = board.link_stats().lost_samples;
    let mut batch: Vec<Sample> = Vec::with_capacity(256);
    let mut volts = vec![0.0; width];
    let mut saturated = vec![0u64; width];
    let mut seen = 0usize;
    while seen < total {
        batch.clear();
        ctx.cancel
            .unless_cancelled(board.read_samples(&mut batch, (total - seen).min(256)))
            .await
            .ok_or_else(|| interrupted(ctx, step))?
            .map_err(RunError::board(step))?;
        for sample in &batch {
            if sample.codes.len() != width {
                return Err(RunError::BadData {
                    step: step.to_owned(),
                    message: format!(
                        "a sample carries {} codes but {} channels are enabled",
                        sample.codes.len(),
                        width
                    ),
                });
            }
            seen += 1;
            if seen <= what.settle {
                continue;
            }
            for (i, &code) in sample.codes.iter().enumerate() {
                if code >= code_max || code <= code_min {
                    saturated[i] += 1;
                }
                volts[i] = f64::from(code) * volts_per_code;
            }
            each(&sample.codes, &volts)?;
        }
        progress.advance(batch.len() as u64);
        if seen > what.settle {
            progress.observe(&ctx.names, &volts);
        }
    }
    if let Some((i, &count)) = saturated.iter().enumerate().find(|(_, c)| **c > 0) {
        return Err(RunError::Saturated {
            step: step.to_owned(),
            channel: ctx.names[i].clone(),
            count,
        });
    }
    let lost = board.link_stats().lost_samples - lost_before;
    if lost as f64 > what.max_lost_fraction * total as f64 {
        return Err(RunError::LinkLoss {
            step: step.to_owned(),
            lost,
            expected: total as u64,
            max_fraction: what.max_lost_fraction,
        });
    }
    Ok(())
}

fn interrupted(ctx: &BoardContext, step: &str) -> RunError {
    RunError::Interrupted {
        step: step.to_owned(),
        reason: ctx.cancel.reason(),
    }
}
