//! The noise characterization run on one board: one recording of the zero input (or the
//! resting sensors), then the Allan analysis of every channel (`procedures::allan`).
//!
//! The samples go straight into one cumulative-sum builder per channel; the raw codes are
//! kept (4 bytes a sample) only to be stored with the run for `strapcal export --samples`.

use strapcal_drivers::{Board, InputSource, Sample};
use strapcal_procedures::allan::{SumsBuilder, analyze_sums};

use super::acquire::BoardContext;
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::{Config, NoiseInput};
use crate::storage::{NoiseChannelRecord, RunEvent};

const STEP: &str = "noise";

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
    board
        .set_input(ctx.mask, input)
        .await
        .map_err(RunError::board(STEP))?;
    board.start_stream().await.map_err(RunError::board(STEP))?;
    let recorded = record(board, ctx, config, progress).await;
    let stopped = board.stop_stream().await.map_err(RunError::board(STEP));
    let (builders, codes) = recorded?;
    stopped?;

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
                        term.map(|x| format!("{s} = {:.3e} ± {:.1e} {}", x.value, x.u, x.unit))
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        );
        log.events.push(RunEvent {
            step: STEP.into(),
            channel: Some(ctx.names[i].clone()),
            kind: "noise".into(),
            message: format!(
                "{} samples at {} Hz ({input_name} input): {summary}",
                noise.samples, n.sample_rate_hz
            ),
        });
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

async fn record(
    board: &mut dyn Board,
    ctx: &BoardContext,
    config: &Config,
    progress: &dyn Progress,
) -> Result<(Vec<SumsBuilder>, Vec<Vec<i32>>), RunError> {
    let n = &config.station.noise;
    let width = ctx.channels.len();
    let wanted = n.samples();
    let total = n.settle_samples + wanted;
    progress.begin(STEP, total as u64);
    let volts_per_code = ctx.identity.volts_per_code();
    let code_max = ctx.identity.code_max();
    let rate_hz = f64::from(n.sample_rate_hz);
    let mut builders = (0..width)
        .map(|i| SumsBuilder::new(rate_hz, i))
        .collect::<Result<Vec<_>, _>>()
        .map_err(RunError::procedure(STEP))?;
    builders.iter_mut().for_each(|b| b.reserve(wanted));
    let mut codes: Vec<Vec<i32>> = (0..width).map(|_| Vec::with_capacity(wanted)).collect();
    let lost_before = board.link_stats().lost_samples;
    let mut batch: Vec<Sample> = Vec::with_capacity(256);
    let mut seen = 0usize;
    while seen < total {
        batch.clear();
        board
            .read_samples(&mut batch, (total - seen).min(256))
            .await
            .map_err(RunError::board(STEP))?;
        for sample in &batch {
            if sample.codes.len() != width {
                return Err(RunError::BadData {
                    step: STEP.into(),
                    message: format!(
                        "a sample carries {} codes but {width} channels are enabled",
                        sample.codes.len()
                    ),
                });
            }
            seen += 1;
            if seen <= n.settle_samples {
                continue;
            }
            for (i, &code) in sample.codes.iter().enumerate() {
                if code >= code_max || code < -code_max {
                    return Err(RunError::Saturated {
                        step: STEP.into(),
                        channel: ctx.names[i].clone(),
                        count: 1,
                    });
                }
                builders[i]
                    .push(f64::from(code) * volts_per_code)
                    .map_err(RunError::procedure(STEP))?;
                codes[i].push(code);
            }
        }
        progress.advance(batch.len() as u64);
    }
    let lost = board.link_stats().lost_samples - lost_before;
    let max_fraction = config.station.channels.max_lost_fraction;
    if lost as f64 > max_fraction * total as f64 {
        return Err(RunError::LinkLoss {
            step: STEP.into(),
            lost,
            expected: total as u64,
            max_fraction,
        });
    }
    Ok((builders, codes))
}
