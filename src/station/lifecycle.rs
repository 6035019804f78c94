//! A run's life around its procedure: the lease heartbeat while it runs, and leaving the
//! board safe when it is interrupted.
//!
//! [`heartbeat`] renews the run's lease (`src/storage/lease.rs`) until the run ends, so a
//! station that dies leaves a lease that expires and the run is later marked `interrupted`.
//! [`stop_interrupted`] stops the stream, switches every input back to its sensor and stops
//! the rig, within a bounded time, when the station is asked to stop mid-run.

use strapcal_drivers::rig::Rig;
use strapcal_drivers::{Board, InputSource};

use super::cancel::CancellableRig;
use crate::storage::{RunLease, StorageError, Store};

/// How long an interrupted run may take to stop its stream and restore its inputs.
const STOP_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(1500);

/// Leaves an interrupted board safe: the stream stopped, every input back on its sensor, the
/// rig stopped; at most [`STOP_TIMEOUT`]. Returns what was done, for the run's events.
pub(super) async fn stop_interrupted(
    board: &mut dyn Board,
    rig: Option<&mut CancellableRig<'_>>,
    channel_count: u8,
) -> String {
    let all_channels = match channel_count {
        0 => 0,
        n if n >= 32 => u32::MAX,
        n => (1u32 << n) - 1,
    };
    let work = async {
        let mut done = Vec::new();
        done.push(match board.stop_stream().await {
            Ok(()) => "stream stopped".to_owned(),
            Err(e) => format!("stopping the stream failed: {e}"),
        });
        done.push(
            match board.set_input(all_channels, InputSource::Sensor).await {
                Ok(()) => "inputs restored to the sensors".to_owned(),
                Err(e) => format!("restoring the inputs failed: {e}"),
            },
        );
        if let Some(rig) = rig {
            done.push(match rig.stop().await {
                Ok(()) => "rig stopped".to_owned(),
                Err(e) => format!("stopping the rig failed: {e}"),
            });
        }
        done.join(", ")
    };
    match tokio::time::timeout(STOP_TIMEOUT, work).await {
        Ok(done) => done,
        Err(_) => format!(
            "the board did not answer within {} ms while stopping",
            STOP_TIMEOUT.as_millis()
        ),
    }
}

/// Renews the lease of run `run_id` every `interval` until the run is no longer running
/// (or the task is dropped with the run).
pub(super) async fn heartbeat(
    store: Store,
    run_id: i64,
    lease: RunLease,
    interval: std::time::Duration,
) {
    let mut ticks = tokio::time::interval(interval);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    ticks.tick().await;
    loop {
        ticks.tick().await;
        match store.heartbeat(run_id, &lease).await {
            Ok(()) => {}
            Err(e @ (StorageError::RunNotRunning { .. } | StorageError::UnknownRun { .. })) => {
                tracing::debug!(run_id, "heartbeat ends: {e}");
                return;
            }
            Err(e) => tracing::warn!(run_id, "heartbeat failed (retried): {e}"),
        }
    }
}
