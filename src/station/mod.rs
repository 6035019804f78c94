//! Orchestration: procedures over boards, one task per board, each with its own stored run.
//!
//! [`calibrate`] runs one board end to end: identify, record the device and a `running` run,
//! run the procedure — the channel calibration ([`channel_run`]), the noise
//! characterization ([`noise_run`]) or the sensor-level calibration ([`sensor_run`]: `accel`,
//! `gyro`, or `full` = channels then both triads) — then store the outcome: the coefficient
//! sets made current only if the run passed, a noise run's recording and analysis, a sensor
//! run's recorded segments (always, for `strapcal export`).
//!
//! While a run is running its lease is renewed by a heartbeat task (`[lease]` in the
//! configuration, `src/storage/lease.rs`). [`RunContext::cancel`] stops every run of the
//! process: the stream is stopped, the inputs are switched back to the sensors, the run is
//! stored `aborted` with the cancellation's reason ([`cancel`]).

mod acceptance;
pub mod acquire;
mod batch;
pub mod boards;
pub mod cancel;
pub mod chambers;
pub mod channel_run;
pub mod error;
mod lifecycle;
pub mod model_write;
pub mod noise_run;
pub mod procedure;
pub mod progress;
pub mod sensor_run;
pub mod thermal_run;

use strapcal_drivers::{Board, SerialNumber};
use tokio_util::task::AbortOnDropHandle;

use crate::config::Config;
use crate::storage::{
    DeviceInfo, NewCoefficientSet, NewRun, NewSensorSet, ReferenceRecord, RunEvent, RunLease,
    RunOutcome, RunStatus, Store,
};
use acquire::BoardContext;
pub use batch::calibrate_all;
pub use cancel::{Cancel, CancellableRig};
use channel_run::{
    ChannelRunOutput, NvmJournal, RunLog, run_channel_calibration, write_and_read_back,
};
pub use error::RunError;
use lifecycle::{heartbeat, stop_interrupted};
pub use procedure::{Fixtures, Procedure, RunContext};
pub use progress::{NoProgress, Progress};
use sensor_run::{Datasheet, SensorRunOutput, run_sensors};
use strapcal_drivers::rig::Rig;

/// What a procedure produced.
enum Produced {
    Channels(ChannelRunOutput),
    Noise(Vec<crate::storage::NoiseChannelRecord>),
    Sensors(Option<ChannelRunOutput>, Box<SensorRunOutput>),
    Thermal(Box<crate::storage::ThermalSetView>),
    Acceptance(acceptance::AcceptanceOutput),
}

/// What happened on one board.
#[derive(Debug)]
pub struct RunReport {
    /// Where the board was.
    pub board: String,
    /// Its serial number, if it identified itself.
    pub serial: Option<SerialNumber>,
    /// The stored run, if one was begun.
    pub run_id: Option<i64>,
    /// How the run ended.
    pub status: RunStatus,
    /// Why it did not pass.
    pub reason: Option<String>,
    /// Channel names of the calibrated channels.
    pub channel_names: Vec<String>,
    /// The channel estimates, if it passed (channels, full).
    pub output: Option<ChannelRunOutput>,
    /// The sensor estimates, if it passed (accel, gyro, full).
    pub sensors: Option<SensorRunOutput>,
    /// What was recorded.
    pub log: RunLog,
    /// The model write after the run (protocol v2 boards; `None`: not attempted).
    pub model_write: Option<model_write::ModelWrite>,
    /// The acceptance run that followed (`acceptance.after_calibration`), if one was made.
    pub acceptance: Option<Box<RunReport>>,
}

fn context_for(
    board_identity: strapcal_drivers::Identity,
    config: &Config,
    cancel: &Cancel,
) -> Result<BoardContext, RunError> {
    let wanted = &config.station.channels.channels;
    let mut channels = Vec::new();
    for (i, name) in board_identity.channel_names.iter().enumerate() {
        if wanted.is_empty() || wanted.contains(name) {
            channels.push(i);
        }
    }
    if let Some(missing) = wanted
        .iter()
        .find(|w| !board_identity.channel_names.contains(w))
    {
        return Err(RunError::BadData {
            step: "identify".into(),
            message: format!(
                "configured channel {missing:?} is not on this board (it has {})",
                board_identity.channel_names.join(", ")
            ),
        });
    }
    if board_identity.channel_names.len() != usize::from(board_identity.channel_count)
        || channels.is_empty()
    {
        return Err(RunError::BadData {
            step: "identify".into(),
            message: format!(
                "board reports {} channels but names {}",
                board_identity.channel_count,
                board_identity.channel_names.len()
            ),
        });
    }
    let mask = channels.iter().fold(0u32, |m, &i| m | (1 << i));
    let names = channels
        .iter()
        .map(|&i| board_identity.channel_names[i].clone())
        .collect();
    Ok(BoardContext {
        identity: board_identity,
        channels,
        names,
        mask,
        cancel: cancel.clone(),
    })
}

/// Calibrates one board end to end and stores the run (no rig: the sensor procedures fail
/// with a clear reason; see [`calibrate_with_rig`]).
pub async fn calibrate(
    board: &mut dyn Board,
    config: &Config,
    store: &Store,
    run: &RunContext,
    progress: &dyn Progress,
) -> anyhow::Result<RunReport> {
    calibrate_with_rig(board, None, config, store, run, progress).await
}

/// What a procedure runs with besides the board: settings, storage, who and what, progress.
struct Job<'a> {
    config: &'a Config,
    store: &'a Store,
    run: &'a RunContext,
    progress: &'a dyn Progress,
    /// The stored run (the NVM transaction records into it).
    run_id: i64,
}

/// Runs the procedure `job.run` names on one board and its rig.
async fn run_procedure(
    board: &mut dyn Board,
    fixtures: Fixtures<'_>,
    ctx: &BoardContext,
    job: &Job<'_>,
    log: &mut RunLog,
) -> anyhow::Result<Result<Produced, RunError>> {
    let Job {
        config,
        store,
        run,
        progress,
        run_id,
    } = *job;
    let nvm = NvmJournal { store, run_id };
    let Fixtures { rig, chamber } = fixtures;
    if run.procedure == Procedure::Thermal {
        return Ok(thermal(board, rig, chamber, ctx, job, log).await);
    }
    if run.procedure == Procedure::Acceptance {
        return acceptance::procedure(board, rig, chamber, ctx, job, log).await;
    }
    let Some(scope) = run.procedure.sensor_scope() else {
        return Ok(match run.procedure {
            Procedure::Noise => {
                noise_run::run_noise(board, ctx, config, store, run_id, progress, log)
                    .await?
                    .map(Produced::Noise)
            }
            _ => run_channel_calibration(board, ctx, config, progress, log, Some(nvm))
                .await
                .map(Produced::Channels),
        });
    };
    let Some(rig) = rig else {
        return Ok(Err(RunError::BadData {
            step: "rig".into(),
            message: format!(
                "procedure {} needs a rig to move the block (--rig prompt | serial:PATH, or a \
                 simulated block, which brings its own)",
                run.procedure.as_str()
            ),
        }));
    };
    let (channels, channel_set) = if run.procedure == Procedure::Full {
        match run_channel_calibration(board, ctx, config, progress, log, None).await {
            Ok(out) => {
                let set = out.coefficients.clone();
                (Some(out), set)
            }
            Err(e) => return Ok(Err(e)),
        }
    } else {
        let set = store
            .current_coefficients(&ctx.identity.serial)
            .await?
            .map(|v| v.channels)
            .unwrap_or_default();
        (None, set)
    };
    let sensors = match run_sensors(
        board,
        ctx,
        rig,
        config,
        &channel_set,
        scope,
        Datasheet::Judge,
        progress,
        log,
    )
    .await
    {
        Ok(s) => s,
        Err(e) => return Ok(Err(e)),
    };
    if let Some(out) = &channels
        && let Err(e) = write_and_read_back(board, ctx, &out.estimates, nvm, log).await
    {
        return Ok(Err(e));
    }
    Ok(Ok(Produced::Sensors(channels, Box::new(sensors))))
}

/// Procedure `thermal`: needs a rig and a chamber.
async fn thermal(
    board: &mut dyn Board,
    rig: Option<&mut dyn Rig>,
    chamber: Option<&mut dyn strapcal_drivers::chamber::Chamber>,
    ctx: &BoardContext,
    job: &Job<'_>,
    log: &mut RunLog,
) -> Result<Produced, RunError> {
    let (Some(rig), Some(chamber)) = (rig, chamber) else {
        return Err(RunError::BadData {
            step: "chamber".into(),
            message: "procedure thermal needs a rig and a temperature chamber (--chamber sim | \
                      serial:PATH | prompt; a simulated block brings both)"
                .into(),
        });
    };
    thermal_run::run_thermal(board, ctx, rig, chamber, job.config, job.progress, log)
        .await
        .map(|set| Produced::Thermal(Box::new(set)))
}

/// Calibrates one board end to end with `rig` moving the block (the sensor procedures) and
/// stores the run.
pub async fn calibrate_with_rig(
    board: &mut dyn Board,
    rig: Option<&mut dyn Rig>,
    config: &Config,
    store: &Store,
    run: &RunContext,
    progress: &dyn Progress,
) -> anyhow::Result<RunReport> {
    let fixtures = Fixtures { rig, chamber: None };
    calibrate_with(board, fixtures, config, store, run, progress).await
}

/// Calibrates one board end to end with the rig and the chamber of `fixtures` and stores
/// the run; with `acceptance.after_calibration`, a `full` or `thermal` run that passed and
/// wrote its model into the block is followed by an acceptance run (its report in
/// [`RunReport::acceptance`]).
pub async fn calibrate_with(
    board: &mut dyn Board,
    fixtures: Fixtures<'_>,
    config: &Config,
    store: &Store,
    run: &RunContext,
    progress: &dyn Progress,
) -> anyhow::Result<RunReport> {
    let Fixtures {
        mut rig,
        mut chamber,
    } = fixtures;
    let again = Fixtures {
        rig: rig.as_mut().map(|r| &mut **r as &mut dyn Rig),
        chamber: chamber
            .as_mut()
            .map(|c| &mut **c as &mut dyn strapcal_drivers::chamber::Chamber),
    };
    let mut report = calibrate_one(board, again, config, store, run, progress).await?;
    let follows = config.station.acceptance.after_calibration
        && matches!(run.procedure, Procedure::Full | Procedure::Thermal)
        && report.status == RunStatus::Passed
        && report.model_write.as_ref().is_some_and(|w| w.active)
        && !run.cancel.is_cancelled();
    if follows {
        let acceptance = RunContext {
            procedure: Procedure::Acceptance,
            flash_model: false,
            ..run.clone()
        };
        let fixtures = Fixtures { rig, chamber };
        let accepted = calibrate_one(board, fixtures, config, store, &acceptance, progress).await?;
        report.acceptance = Some(Box::new(accepted));
    }
    Ok(report)
}

/// One stored run of `run.procedure`.
async fn calibrate_one(
    board: &mut dyn Board,
    fixtures: Fixtures<'_>,
    config: &Config,
    store: &Store,
    run: &RunContext,
    progress: &dyn Progress,
) -> anyhow::Result<RunReport> {
    let Fixtures { rig, mut chamber } = fixtures;
    let describe = board.describe();
    let mut report = RunReport {
        board: describe.clone(),
        serial: None,
        run_id: None,
        status: RunStatus::Failed,
        reason: None,
        channel_names: Vec::new(),
        output: None,
        sensors: None,
        log: RunLog::default(),
        model_write: None,
        acceptance: None,
    };
    let cancel = &run.cancel;
    let identified = cancel
        .unless_cancelled(board.identify())
        .await
        .unwrap_or_else(|| Err(cancel.error("identify")));
    if cancel.is_cancelled() {
        report.status = RunStatus::Aborted;
        report.reason = Some(format!("{} before a run was begun", cancel.reason()));
        progress.finish(&format!("{describe}: {}", cancel.reason()));
        return Ok(report);
    }
    let identity = match identified {
        Ok(identity) => identity,
        Err(e) => {
            let e = RunError::board("identify")(e);
            report.status = e.status();
            report.reason = Some(e.to_string());
            progress.finish(&format!("{describe}: {e}"));
            return Ok(report);
        }
    };
    let serial = identity.serial.clone();
    report.serial = Some(serial.clone());
    if let Some(expected) = &run.expected_serial
        && !expected.as_str().eq_ignore_ascii_case(serial.as_str())
    {
        let e = RunError::BadData {
            step: "identify".into(),
            message: format!(
                "the board identifies as {serial}, not {expected} as entered: wrong block on \
                 this board? Nothing was stored"
            ),
        };
        report.status = e.status();
        report.reason = Some(e.to_string());
        progress.finish(&format!("{describe}: {e}"));
        return Ok(report);
    }
    report.log.tap = progress.event_tap();
    store
        .upsert_device(&DeviceInfo {
            serial: serial.clone(),
            firmware_version: identity.firmware_version.clone(),
            channel_names: identity.channel_names.clone(),
            adc_bits: identity.adc_bits,
            adc_full_scale_v: identity.adc_full_scale_v,
        })
        .await?;
    let r = &config.station.reference;
    let lease = RunLease::this_process(config.station.lease.expiry());
    let run_id = store
        .begin_run_with_lease(
            &NewRun {
                serial: serial.clone(),
                procedure: run.procedure.as_str().into(),
                started_at: chrono::Utc::now(),
                station_id: config.station.station_id.clone(),
                operator: run.operator.clone(),
                config_toml: config.toml.clone(),
                reference: ReferenceRecord {
                    instrument: r.instrument.clone(),
                    certificate: r.certificate.clone(),
                    value_v: r.value_v,
                    u_v: r.u_v,
                },
                software_version: run.software_version.clone(),
                board: describe.clone(),
            },
            &lease,
        )
        .await?;
    report.run_id = Some(run_id);
    progress.run_begun(serial.as_str(), run_id);
    let _heartbeat = AbortOnDropHandle::new(tokio::spawn(heartbeat(
        store.clone(),
        run_id,
        lease,
        config.station.lease.heartbeat(),
    )));

    let channel_count = identity.channel_count;
    let identity_v = identity.clone();
    let mut rig = rig.map(|r| CancellableRig::new(r, cancel.clone()));
    // A board in an unknown state (left streaming by a host that vanished) is made known
    // before anything else; a link lost here is stored with the run like any other.
    let mut connected = board
        .reset_to_known_state(identity.all_channels_mask())
        .await
        .map_err(RunError::board("connect"));
    // A v2 board a previous host left in compensated output streams raw codes again.
    if connected.is_ok()
        && identity.has_capability(strapcal_drivers::board::capability::COMPENSATED_OUTPUT)
    {
        connected = board
            .set_output(strapcal_drivers::OutputMode::Raw)
            .await
            .map_err(RunError::board("connect"));
    }
    let mut result = match connected.and_then(|()| context_for(identity, config, cancel)) {
        Ok(ctx) => {
            report.channel_names = ctx.names.clone();
            let job = Job {
                config,
                store,
                run,
                progress,
                run_id,
            };
            let fixtures = Fixtures {
                rig: rig.as_mut().map(|r| r as &mut dyn Rig),
                chamber: chamber
                    .take()
                    .map(|c| c as &mut dyn strapcal_drivers::chamber::Chamber),
            };
            run_procedure(board, fixtures, &ctx, &job, &mut report.log).await?
        }
        Err(e) => Err(e),
    };
    if cancel.is_cancelled() && result.is_err() {
        let stopped = stop_interrupted(board, rig.as_mut(), channel_count).await;
        report.log.event("end", None, "interrupted", stopped);
        result = Err(RunError::Interrupted {
            step: match result {
                Err(RunError::Interrupted { step, .. }) => step,
                _ => "end".into(),
            },
            reason: cancel.reason(),
        });
    }
    let stats = board.link_stats();
    report.log.events.push(RunEvent::new(
        "end",
        None,
        "link",
        format!(
            "frames ok {}, crc errors {}, framing errors {}, oversize {}, malformed {}, lost samples {}",
            stats.frames_ok, stats.crc_errors, stats.framing_errors, stats.oversize_frames, stats.malformed, stats.lost_samples
        ),
    ));
    store
        .add_measurements(run_id, &report.log.measurements)
        .await?;
    // Recorded sensor segments are kept whether the run passed or not (re-analysis).
    if !report.log.segments.is_empty() {
        store
            .add_sensor_segments(run_id, &report.log.segments)
            .await?;
    }
    for event in &report.log.events {
        store.add_event(run_id, event).await?;
    }
    match result {
        Ok(Produced::Thermal(set)) => {
            store
                .finish_run(run_id, RunOutcome::PassedThermal(set))
                .await?;
            report.status = RunStatus::Passed;
            report.model_write = model_write::write_current_model(
                board,
                &identity_v,
                config,
                store,
                &serial,
                Some(run_id),
            )
            .await?;
            progress.finish(&format!(
                "{serial}: thermal set stored (run {run_id}){}",
                model_write::note(&report.model_write)
            ));
        }
        Ok(Produced::Acceptance(out)) => {
            store.finish_run(run_id, RunOutcome::Measured).await?;
            report.status = RunStatus::Passed;
            progress.finish(&format!(
                "{serial}: accepted, {} points within [acceptance] (run {run_id})",
                out.points
            ));
        }
        Ok(Produced::Noise(channels)) => {
            store.add_noise(run_id, &channels).await?;
            store.finish_run(run_id, RunOutcome::Measured).await?;
            report.status = RunStatus::Passed;
            progress.finish(&format!("{serial}: noise recorded (run {run_id})"));
        }
        Ok(Produced::Sensors(channels, sensors)) => {
            let mut sets = Vec::new();
            if let Some(v) = &sensors.accel_view {
                sets.push(NewSensorSet::Accelerometer(v.clone()));
            }
            if let Some(v) = &sensors.gyro_view {
                sets.push(NewSensorSet::Gyro(v.clone()));
            }
            let outcome = RunOutcome::PassedSensors {
                channel: channels.as_ref().map(|c| NewCoefficientSet {
                    kind: "channel".into(),
                    channels: c.coefficients.clone(),
                }),
                sensors: sets,
            };
            store.finish_run(run_id, outcome).await?;
            report.status = RunStatus::Passed;
            report.output = channels;
            report.sensors = Some(*sensors);
            report.model_write = model_write::write_current_model(
                board,
                &identity_v,
                config,
                store,
                &serial,
                Some(run_id),
            )
            .await?;
            progress.finish(&format!(
                "{serial}: passed (run {run_id}){}",
                model_write::note(&report.model_write)
            ));
        }
        Ok(Produced::Channels(output)) => {
            let set = NewCoefficientSet {
                kind: "channel".into(),
                channels: output.coefficients.clone(),
            };
            store.finish_run(run_id, RunOutcome::Passed(set)).await?;
            report.status = RunStatus::Passed;
            report.output = Some(output);
            progress.finish(&format!("{serial}: passed (run {run_id})"));
        }
        Err(e) => {
            let reason = e.to_string();
            tracing::warn!(%serial, run_id, "run did not pass: {reason}");
            report.status = e.status();
            let outcome = match report.status {
                RunStatus::Aborted => RunOutcome::Aborted {
                    reason: reason.clone(),
                },
                _ => RunOutcome::Failed {
                    reason: reason.clone(),
                },
            };
            store.finish_run(run_id, outcome).await?;
            progress.finish(&format!("{serial}: {} — {reason}", report.status.as_str()));
            report.reason = Some(reason);
        }
    }
    Ok(report)
}
