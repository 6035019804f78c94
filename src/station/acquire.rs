//! One acquisition: switch the inputs, let them settle, collect N cycles of M samples.
//!
//! Codes become nominal volts here (`v = code · volts_per_code`); saturated codes, samples
//! of the wrong width and excessive link loss stop the step with the channel named.

use strapcal_drivers::{Board, Identity, InputSource, Sample};
use strapcal_procedures::cycles::{CycleAccumulator, StageData};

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

/// Runs one acquisition; the stream is stopped again on every path.
pub async fn acquire(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Acquisition<'_>,
    progress: &dyn Progress,
) -> Result<StageData, RunError> {
    let step = what.step;
    board
        .set_input(ctx.mask, what.input)
        .await
        .map_err(RunError::board(step))?;
    board.start_stream().await.map_err(RunError::board(step))?;
    let result = collect(board, ctx, what, progress).await;
    let stopped = board.stop_stream().await.map_err(RunError::board(step));
    let data = result?;
    stopped?;
    Ok(data)
}

async fn collect(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Acquisition<'_>,
    progress: &dyn Progress,
) -> Result<StageData, RunError> {
    let step = what.step;
    let volts_per_code = ctx.identity.volts_per_code();
    let code_max = ctx.identity.code_max();
    let code_min = -code_max - 1;
    let width = ctx.channels.len();
    let wanted = what.cycles * what.samples_per_cycle;
    let total = (what.settle + wanted) as u64;
    progress.begin(step, total);

    let lost_before = board.link_stats().lost_samples;
    let mut acc =
        CycleAccumulator::new(width, what.samples_per_cycle).map_err(RunError::procedure(step))?;
    let mut batch: Vec<Sample> = Vec::with_capacity(256);
    let mut volts = vec![0.0; width];
    let mut saturated = vec![0u64; width];
    let mut seen = 0usize;
    while seen < what.settle + wanted {
        batch.clear();
        let room = what.settle + wanted - seen;
        board
            .read_samples(&mut batch, room.min(256))
            .await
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
            acc.push(&volts).map_err(RunError::procedure(step))?;
        }
        progress.advance(batch.len() as u64);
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
            expected: total,
            max_fraction: what.max_lost_fraction,
        });
    }
    Ok(acc.finish())
}
