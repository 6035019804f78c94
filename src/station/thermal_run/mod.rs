//! Procedure `thermal` (issue 13, docs/thermal.md): every sensor-level and channel parameter
//! as a function of temperature, by the soak method or the ramp method ([`ramp`]).
//!
//! Soak: for each `[thermal]` setpoint in order: the chamber is commanded there and the block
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

mod channel_shift;
mod channels;
mod model;
mod ramp;
mod ramp_model;
mod setpoint;
mod soak;
mod window_drift;

use strapcal_drivers::Board;
use strapcal_drivers::chamber::Chamber;
use strapcal_drivers::rig::Rig;

use super::acquire::BoardContext;
use super::channel_run::RunLog;
use super::error::RunError;
use super::progress::Progress;
use crate::config::{Config, ThermalMethod};
use crate::storage::ThermalSetView;

pub use channels::MonitorChannels;
pub use ramp::{RampResult, RampSoak};
pub use setpoint::{SetpointResult, TemperatureReading};
pub use soak::{Soaked, chamber_error, soak_at};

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
        describe_plan(config, chamber, rig),
    );
    // Refused before anything starts: a temperature or a rate the chamber cannot do.
    let limits = chamber.limits();
    let (targets, ramp) = match t.method {
        ThermalMethod::Soak => (
            &t.setpoints_c,
            (t.ramp_c_per_min > 0.0).then_some(t.ramp_c_per_min),
        ),
        ThermalMethod::Ramp => (&t.ramp_path_c, Some(t.ramp_rate_c_per_min)),
    };
    for &setpoint_c in targets {
        limits
            .check(&chamber.describe(), setpoint_c, ramp)
            .map_err(soak::chamber_error("thermal plan", chamber.describe()))?;
    }
    let result = match t.method {
        ThermalMethod::Soak => {
            run_setpoints(board, ctx, rig, chamber, config, &monitor, progress, log)
                .await
                .map(Measured::Soak)
        }
        ThermalMethod::Ramp => {
            ramp::run_ramp(board, ctx, rig, chamber, config, &monitor, progress, log)
                .await
                .map(Measured::Ramp)
        }
    };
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
    let measured = result?;
    let set = model::thermal_set(measured.as_model(), &ctx.names, &monitor, config)?;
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
    if let Some(message) = hysteresis_summary(&set) {
        log.event("thermal fit", None, "hysteresis", message);
    }
    Ok(set)
}

/// What was measured, owned.
enum Measured {
    Soak(Vec<SetpointResult>),
    Ramp(RampResult),
}

impl Measured {
    fn as_model(&self) -> model::Measured<'_> {
        match self {
            Measured::Soak(s) => model::Measured::Soak(s),
            Measured::Ramp(r) => model::Measured::Ramp(r),
        }
    }
}

/// The plan, for the run's events.
fn describe_plan(config: &Config, chamber: &dyn Chamber, rig: &dyn Rig) -> String {
    let t = &config.station.thermal;
    let method = match t.method {
        ThermalMethod::Soak => format!(
            "soak method: setpoints {:?} °C (held out {:?}), ramp {} °C/min",
            t.setpoints_c, t.held_out_c, t.ramp_c_per_min
        ),
        ThermalMethod::Ramp => format!(
            "ramp method: soak where the run starts, then legs to {:?} °C at {} °C/min (each \
             ends once the block moves < {} °C/min, at most {} windows), soaks after the \
             legs to {:?} °C, every {}th window held out, sensor steps forward and back",
            t.ramp_path_c,
            t.ramp_rate_c_per_min,
            t.ramp_end_rate_c_per_min,
            t.ramp_max_windows_per_leg,
            t.ramp_soaks_c,
            t.ramp_held_out_every
        ),
    };
    format!(
        "{method} on {} with {}: soaked when the block changes < {} °C/min and every sensor \
         < {} mg/min, {} (°/h)/min over {} s (at most {} s per soak), polynomials about {} °C \
         up to order {} ({:?})",
        chamber.describe(),
        rig.describe(),
        t.soak_max_rate_c_per_min,
        t.soak_max_accel_trend_mg_per_min,
        t.soak_max_gyro_trend_deg_h_per_min,
        t.soak_window_s,
        t.max_soak_s,
        t.t0_c,
        t.max_order,
        t.order_criterion
    )
}

/// The largest hysteresis of each model relative to its u, when the fit has the term.
fn hysteresis_summary(set: &ThermalSetView) -> Option<String> {
    let mut parts = Vec::new();
    for (what, group) in [
        ("accelerometers", &set.accelerometer),
        ("gyros", &set.gyro),
        ("channels", &set.channels),
    ] {
        let largest = group
            .model
            .parameters
            .iter()
            .filter_map(|p| p.hysteresis.as_ref().map(|h| (p, h)))
            .max_by(|a, b| {
                let z = |h: &strapcal_procedures::thermal::Hysteresis| (h.value / h.u).abs();
                z(a.1).total_cmp(&z(b.1))
            });
        if let Some((p, h)) = largest {
            parts.push(format!(
                "{what}: largest {} = {:.3e} ± {:.1e} {} at T0",
                p.name, h.value, h.u, p.unit
            ));
        }
    }
    (!parts.is_empty()).then(|| format!("heating minus cooling — {}", parts.join("; ")))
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
