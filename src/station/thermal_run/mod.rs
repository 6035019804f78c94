//! Procedure `thermal` (issue 13, docs/thermal.md): every sensor-level and channel parameter
//! as a function of temperature, by the soak method.
//!
//! For each `[thermal]` setpoint in order: the chamber is commanded there and the block
//! watched until it has soaked ([`soak`]); the temperature sensors and the chamber's
//! reference probe are read; the channels are calibrated (offset and gain at that board
//! temperature) and, with that channel set, the accelerometers and gyros (the positions and
//! rates of procedure `full`); the temperatures are read again ([`setpoint`]). Then the
//! temperature sensors are calibrated against the probe and each model is fitted across the
//! setpoints, the held-out setpoints verifying it ([`model`]).
//!
//! The block's NVM is not written: a thermal set is stored and served (`strapcal
//! compensate`, the API); the block's own model is issue 14's. Nothing becomes current
//! unless every setpoint passed and the fits succeeded: a chamber that never gets there, an
//! alarm, a lost chamber, an open temperature sensor abort the run with the reason. The
//! chamber is told to stop at the end of every run.

mod channels;
mod model;
mod setpoint;
mod soak;

use strapcal_drivers::Board;
use strapcal_drivers::chamber::Chamber;
use strapcal_drivers::rig::Rig;

use super::acquire::BoardContext;
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::Config;
use crate::storage::ThermalSetView;

pub use channels::MonitorChannels;
pub use setpoint::{SetpointResult, TemperatureReading};
pub use soak::Soaked;

/// Runs the thermal procedure on an identified board with `rig` moving the block and
/// `chamber` around it.
pub async fn run_thermal(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    chamber: &mut dyn Chamber,
    config: &Config,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<ThermalSetView, RunError> {
    let t = &config.station.thermal;
    let monitor = MonitorChannels::new(ctx, config)?;
    log.event(
        "thermal plan",
        None,
        "plan",
        format!(
            "soak method on {} with {}: setpoints {:?} °C (held out {:?}), ramp {} °C/min, \
             soaked when the block changes < {} °C/min and every sensor < {} mg/min, \
             {} (°/h)/min over {} s (at most {} s per setpoint), polynomials about {} °C up \
             to order {} ({:?})",
            chamber.describe(),
            rig.describe(),
            t.setpoints_c,
            t.held_out_c,
            t.ramp_c_per_min,
            t.soak_max_rate_c_per_min,
            t.soak_max_accel_trend_mg_per_min,
            t.soak_max_gyro_trend_deg_h_per_min,
            t.soak_window_s,
            t.max_soak_s,
            t.t0_c,
            t.max_order,
            t.order_criterion
        ),
    );
    // Refused before anything starts: a setpoint the chamber cannot reach.
    let limits = chamber.limits();
    let ramp = (t.ramp_c_per_min > 0.0).then_some(t.ramp_c_per_min);
    for &setpoint_c in &t.setpoints_c {
        limits
            .check(&chamber.describe(), setpoint_c, ramp)
            .map_err(soak::chamber_error("thermal plan", chamber.describe()))?;
    }
    let result = run_setpoints(board, ctx, rig, chamber, config, &monitor, progress, log).await;
    // Either way the chamber is told to stop (heating and cooling off): best effort, the run
    // ends as it would have.
    match chamber.stop().await {
        Ok(()) => log.event(
            "thermal end",
            None,
            "chamber",
            format!("{}: stopped", chamber.describe()),
        ),
        Err(stop) => log.event(
            "thermal end",
            None,
            "chamber",
            format!("{}: stop failed: {stop}", chamber.describe()),
        ),
    }
    let results = result?;
    let set = model::thermal_set(&results, &ctx.names, &monitor, config)?;
    log.event(
        "thermal fit",
        None,
        "fit",
        format!(
            "calibrated {:.2} … {:.2} °C; orders accel {:?}, gyro {:?}; Birge ratios {:.2}, \
             {:.2}, {:.2} (accelerometers, gyros, channels)",
            set.range_c[0],
            set.range_c[1],
            set.accelerometer
                .model
                .parameters
                .iter()
                .map(|p| p.order)
                .collect::<Vec<_>>(),
            set.gyro
                .model
                .parameters
                .iter()
                .map(|p| p.order)
                .collect::<Vec<_>>(),
            set.accelerometer.model.birge_ratio,
            set.gyro.model.birge_ratio,
            set.channels.model.birge_ratio,
        ),
    );
    Ok(set)
}

#[allow(clippy::too_many_arguments)]
async fn run_setpoints(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    chamber: &mut dyn Chamber,
    config: &Config,
    monitor: &MonitorChannels,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<Vec<SetpointResult>, RunError> {
    let mut results = Vec::new();
    for &setpoint_c in &config.station.thermal.setpoints_c {
        results.push(
            setpoint::calibrate_at(
                board, ctx, rig, chamber, config, setpoint_c, monitor, progress, log,
            )
            .await?,
        );
    }
    Ok(results)
}
