//! The two-stage channel calibration run on one board (method notes, section 3).
//!
//! pilot (zero input) → N from the measured noise → K × (zero stage, full-scale stage) →
//! robust stage rejection and averaging over stages → verification with the new
//! coefficients → write to NVM and read back, as a transaction ([`write_and_read_back`]:
//! restore the previous contents if the new set does not verify). The math lives in
//! `strapcal-procedures`; this file only sequences the board and records what happened.

use strapcal_drivers::{Board, ChannelCoefficients, InputSource};
use strapcal_procedures::channel::{
    ChannelEstimate, StageEstimate, combine_stages, stage_estimate,
};
use strapcal_procedures::plan::{CyclePlan, plan_cycles};
use strapcal_procedures::verdict::{Measurement, Verdict};
use strapcal_procedures::verify::verification_measurements;

use super::acquire::{Acquisition, BoardContext, acquire};
use super::error::RunError;
use super::progress::Progress;
use crate::config::Config;
use crate::storage::{
    ChannelCoefficientRecord, MeasurementRecord, NvmState, RunEvent, StorageError, Store,
};

/// What a run recorded, kept even when the run fails (so it is stored with the failure).
#[derive(Debug, Default, Clone)]
pub struct RunLog {
    /// Measurements with limits and verdicts.
    pub measurements: Vec<MeasurementRecord>,
    /// Events (plan, rejected stages, link statistics).
    pub events: Vec<RunEvent>,
    /// Recorded sensor segments (sensor procedures), stored for `strapcal export`.
    pub segments: Vec<super::sensor_run::RecordedSegment>,
    /// What the run left in the block's NVM (`None`: it never wrote the NVM).
    pub nvm_state: Option<NvmState>,
    /// Who hears of events as they are recorded (the browser panel).
    pub tap: super::progress::EventTap,
}

impl RunLog {
    pub(crate) fn event(&mut self, step: &str, channel: Option<&str>, kind: &str, message: String) {
        tracing::info!(step, channel, kind, "{message}");
        let event = RunEvent::new(step, channel.map(str::to_owned), kind, message);
        self.tap.send(&event);
        self.events.push(event);
    }

    pub(crate) fn measurement(&mut self, m: &Measurement, names: &[String]) {
        self.measurements.push(MeasurementRecord {
            step: m.step.clone(),
            channel: m.channel.map(|i| names[i].clone()),
            name: m.name.clone(),
            value: m.value,
            unit: m.unit.clone(),
            u: m.u,
            lower_limit: m.limits.map(|l| l.lower),
            upper_limit: m.limits.map(|l| l.upper),
            verdict: m.verdict.map(|v| v.as_str().to_owned()),
        });
    }
}

/// The result of a passed channel calibration.
#[derive(Debug, Clone)]
pub struct ChannelRunOutput {
    /// The cycle plan chosen from the pilot.
    pub plan: CyclePlan,
    /// Per calibrated channel, in [`BoardContext::channels`] order.
    pub estimates: Vec<ChannelEstimate>,
    /// The same, as stored.
    pub coefficients: Vec<ChannelCoefficientRecord>,
}

/// Runs the channel calibration on `board`; `log` collects what happened either way.
///
/// With `nvm` the coefficients are written into the block's NVM and read back before
/// returning ([`write_and_read_back`], recording into that run); without it the caller does
/// that once the rest of its procedure has passed (the `full` procedure), so a failed run
/// never leaves NVM ahead of the database.
pub async fn run_channel_calibration(
    board: &mut dyn Board,
    ctx: &BoardContext,
    config: &Config,
    progress: &dyn Progress,
    log: &mut RunLog,
    nvm: Option<NvmJournal<'_>>,
) -> Result<ChannelRunOutput, RunError> {
    let c = &config.station.channels;
    let reference = config.reference();
    board
        .configure(c.sample_rate_hz, ctx.mask)
        .await
        .map_err(RunError::board("configure"))?;
    let acq = |step: &'static str, input, cycles| Acquisition {
        step,
        input,
        settle: c.settle_samples,
        cycles,
        samples_per_cycle: c.samples_per_cycle,
        max_lost_fraction: c.max_lost_fraction,
    };

    // Pilot: the noise of the zero input decides N (procedures::plan).
    let pilot = acquire(
        board,
        ctx,
        &acq("pilot", InputSource::Zero, c.pilot_cycles),
        progress,
    )
    .await?;
    let plan = plan_cycles(&pilot, &config.cycle_plan()).map_err(RunError::procedure("pilot"))?;
    // With an Allan pilot, M and N come from the Allan deviation instead (noise_run).
    let (plan, samples_per_cycle) = if c.allan_pilot_s > 0.0 {
        super::noise_run::allan_cycle_plan(board, ctx, config, progress).await?
    } else {
        (plan, c.samples_per_cycle)
    };
    let acq = |step: &'static str, input, cycles| Acquisition {
        samples_per_cycle,
        ..acq(step, input, cycles)
    };
    log.event(
        "pilot",
        Some(&ctx.names[plan.limiting_channel]),
        "plan",
        format!(
            "N = {} cycles of {} samples × {} stages{}; predicted offset u up to {:.3e} V (target {:.3e} V){}",
            plan.cycles,
            samples_per_cycle,
            c.stages,
            if c.allan_pilot_s > 0.0 { " (from the Allan pilot)" } else { "" },
            plan.predicted_offset_u_v.iter().cloned().fold(0.0, f64::max),
            c.target_offset_u_v,
            if plan.target_reached { "" } else { "; target NOT reachable within max_cycles" }
        ),
    );

    // K stages of zero + full scale.
    let mut stages: Vec<Vec<StageEstimate>> = Vec::with_capacity(c.stages);
    for k in 0..c.stages {
        let zero_step = format!("stage {} zero", k + 1);
        let full_step = format!("stage {} full_scale", k + 1);
        let zero = acquire(
            board,
            ctx,
            &Acquisition {
                step: &zero_step,
                ..acq("", InputSource::Zero, plan.cycles)
            },
            progress,
        )
        .await?;
        let full = acquire(
            board,
            ctx,
            &Acquisition {
                step: &full_step,
                ..acq("", InputSource::Reference, plan.cycles)
            },
            progress,
        )
        .await?;
        let estimate = stage_estimate(&zero, &full, reference)
            .map_err(RunError::procedure(full_step.clone()))?;
        let tolerance = config.station.reference.gain_tolerance;
        if let Some((i, e)) = estimate
            .iter()
            .enumerate()
            .find(|(_, e)| (e.gain - 1.0).abs() > tolerance)
        {
            return Err(RunError::ReferenceOutOfTolerance {
                step: full_step,
                channel: ctx.names[i].clone(),
                gain: e.gain,
                tolerance,
            });
        }
        stages.push(estimate);
    }

    let combined = combine_stages(&stages, reference, config.outlier_rule())
        .map_err(RunError::procedure("combine"))?;
    for r in &combined.rejections {
        log.event(
            &format!("stage {}", r.stage + 1),
            Some(&ctx.names[r.channel]),
            "stage_rejected",
            format!(
                "{} {:.4e} V rejected: {:.1} robust deviations from the median {:.4e} V (scale {:.2e} V)",
                r.quantity, r.value_v, r.score, r.median_v, r.scale_v
            ),
        );
    }
    for (i, e) in combined.channels.iter().enumerate() {
        let name = &ctx.names[i];
        let info = |name: &str, value: f64, unit: &str, u: f64| Measurement {
            step: "calibration".into(),
            channel: Some(i),
            name: name.into(),
            value,
            unit: unit.into(),
            u,
            limits: None,
            verdict: None,
        };
        log.measurement(&info("offset", e.offset_v, "V", e.offset_u_v), &ctx.names);
        log.measurement(&info("gain", e.gain, "1", e.gain_u), &ctx.names);
        if e.offset_birge_applied {
            log.event(
                "combine",
                Some(name),
                "birge",
                format!(
                    "stages disagree beyond their noise: offset u scaled by the Birge ratio {:.2}",
                    e.offset_birge_ratio
                ),
            );
        }
    }

    // Verification with the new coefficients, on fresh data.
    let cycles = if config.station.verification.cycles > 0 {
        config.station.verification.cycles
    } else {
        plan.cycles
    };
    let zero = acquire(
        board,
        ctx,
        &acq("verification zero", InputSource::Zero, cycles),
        progress,
    )
    .await?;
    let full = acquire(
        board,
        ctx,
        &acq("verification full_scale", InputSource::Reference, cycles),
        progress,
    )
    .await?;
    let checks = verification_measurements(
        &zero,
        &full,
        &combined.channels,
        reference,
        &config.verification_limits(),
    )
    .map_err(RunError::procedure("verification"))?;
    let mut failed = Vec::new();
    for m in &checks {
        log.measurement(m, &ctx.names);
        if m.verdict == Some(Verdict::Fail) {
            let channel = m.channel.map(|i| ctx.names[i].as_str()).unwrap_or("-");
            failed.push(format!(
                "{channel} {} = {:.3e} {} ± {:.1e}",
                m.name, m.value, m.unit, m.u
            ));
        }
    }
    if !failed.is_empty() {
        return Err(RunError::VerificationFailed(format!(
            "outside limits: {}",
            failed.join("; ")
        )));
    }

    if let Some(journal) = nvm {
        write_and_read_back(board, ctx, &combined.channels, journal, log).await?;
    }
    let coefficients = combined
        .channels
        .iter()
        .enumerate()
        .map(|(i, e)| ChannelCoefficientRecord {
            index: ctx.channels[i] as u32,
            name: ctx.names[i].clone(),
            offset_v: e.offset_v,
            offset_u_v: e.offset_u_v,
            gain: e.gain,
            gain_u: e.gain_u,
        })
        .collect();
    Ok(ChannelRunOutput {
        plan,
        estimates: combined.channels,
        coefficients,
    })
}

/// Where the NVM transaction records, as it goes, what it left in the block: the stored run.
#[derive(Debug, Clone, Copy)]
pub struct NvmJournal<'a> {
    /// The station database.
    pub store: &'a Store,
    /// The running run.
    pub run_id: i64,
}

impl NvmJournal<'_> {
    async fn record(
        &self,
        state: NvmState,
        contents: Option<&[ChannelCoefficients]>,
        log: &mut RunLog,
    ) -> Result<(), RunError> {
        self.store
            .record_nvm(self.run_id, state, contents)
            .await
            .map_err(|source: StorageError| RunError::NvmJournal {
                state: state.as_str(),
                source,
            })?;
        log.nvm_state = Some(state);
        Ok(())
    }
}

/// Writes the coefficients into NVM as a transaction, keeping what NVM holds for channels
/// not calibrated.
///
/// read the previous contents → record `unverified` → write → read back and compare bit for
/// bit → record `new`. If the write is refused or fails, the board goes silent, or the read-back
/// differs, the previous contents are written back and read back: `restored` if they verify,
/// else the run keeps `unverified` (the block's NVM matches no stored set). Every step is a
/// run event (step `nvm`). A blank NVM (or one of another length than the board's channels)
/// counts as the neutral table, offset 0 V and gain 1 on every channel. Any failure fails the
/// run, its reason saying what the NVM holds now.
pub async fn write_and_read_back(
    board: &mut dyn Board,
    ctx: &BoardContext,
    estimates: &[ChannelEstimate],
    journal: NvmJournal<'_>,
    log: &mut RunLog,
) -> Result<(), RunError> {
    let count = usize::from(ctx.identity.channel_count);
    let found = board
        .read_coefficients()
        .await
        .map_err(RunError::board("nvm_read"))?;
    let previous = if found.len() == count {
        log.event(
            "nvm",
            None,
            "nvm_read",
            format!("read the NVM before writing: {count} channels kept for a restore"),
        );
        found
    } else {
        log.event(
            "nvm",
            None,
            "nvm_read",
            format!(
                "read the NVM before writing: {} entries for {count} channels (blank); a \
                 restore writes the neutral table (offset 0 V, gain 1)",
                found.len()
            ),
        );
        vec![
            ChannelCoefficients {
                offset_v: 0.0,
                gain: 1.0
            };
            count
        ]
    };
    let mut table = previous.clone();
    for (e, &index) in estimates.iter().zip(&ctx.channels) {
        table[index] = ChannelCoefficients {
            offset_v: e.offset_v,
            gain: e.gain,
        };
    }
    // Write-ahead: a run that dies from here on says its NVM matches no stored set.
    journal.record(NvmState::Unverified, None, log).await?;
    let cause = match write_verified(board, ctx, &table, "nvm_write", "nvm_readback").await {
        Ok(()) => {
            journal.record(NvmState::New, Some(&table), log).await?;
            log.event(
                "nvm",
                None,
                "nvm_verified",
                format!("wrote {count} channels and read them back bit for bit"),
            );
            return Ok(());
        }
        Err(cause) => cause,
    };
    log.event(
        "nvm",
        None,
        "nvm_not_verified",
        format!("the new set is not verified ({cause}); restoring the previous contents"),
    );
    let nvm = match write_verified(board, ctx, &previous, "nvm_restore", "nvm_restore_readback")
        .await
    {
        Ok(()) => {
            journal
                .record(NvmState::Restored, Some(&previous), log)
                .await?;
            log.event(
                "nvm",
                None,
                "nvm_restored",
                "the previous contents are back, read back bit for bit".into(),
            );
            "the previous NVM contents were restored and read back".to_owned()
        }
        Err(e) => {
            log.nvm_state = Some(NvmState::Unverified);
            log.event(
                "nvm",
                None,
                "nvm_unverified",
                format!("the restore is not verified either ({e}): the block's NVM matches no stored set"),
            );
            format!(
                "restoring the previous NVM contents failed too ({e}): the block's NVM matches \
                 no stored set"
            )
        }
    };
    Err(RunError::NvmNotCommitted {
        cause: Box::new(cause),
        nvm,
    })
}

/// Writes `table` and reads it back; any difference (bit for bit) is an error.
async fn write_verified(
    board: &mut dyn Board,
    ctx: &BoardContext,
    table: &[ChannelCoefficients],
    write_step: &str,
    read_step: &str,
) -> Result<(), RunError> {
    board
        .write_coefficients(table)
        .await
        .map_err(RunError::board(write_step))?;
    let read = board
        .read_coefficients()
        .await
        .map_err(RunError::board(read_step))?;
    if read.len() != table.len() {
        return Err(RunError::ReadbackLength {
            step: read_step.to_owned(),
            wrote: table.len(),
            read: read.len(),
        });
    }
    for (i, (w, r)) in table.iter().zip(&read).enumerate() {
        if w.offset_v.to_bits() != r.offset_v.to_bits() || w.gain.to_bits() != r.gain.to_bits() {
            return Err(RunError::ReadbackMismatch {
                step: read_step.to_owned(),
                channel: ctx
                    .identity
                    .channel_names
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| i.to_string()),
                wrote_offset_v: w.offset_v,
                wrote_gain: w.gain,
                read_offset_v: r.offset_v,
                read_gain: r.gain,
            });
        }
    }
    Ok(())
}
