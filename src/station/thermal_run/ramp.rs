//! The ramp method (docs/thermal.md, "The ramp method"; after Niu et al., Sensors 13(9),
//! 2013): the block is soaked once where the run starts (the temperature sensors' first
//! comparison with the probe), then the chamber air is driven along `thermal.ramp_path_c`
//! at `ramp_rate_c_per_min`, each move a heating or a cooling leg, while the station
//! calibrates continuously: window after window of channels and sensors, with no soak in
//! between, each window indexed by the block's own temperature sensors.
//!
//! - Every window's sensor steps run as a palindrome (`sensors.palindrome`: A B … B A), so a
//!   drift linear in time — the block warming through the window — sits at the window's
//!   midpoint for every position and rate alike: it cancels in the scale factors and
//!   misalignments, and the estimate belongs to the mean of the readings around it.
//! - A window is a heating or a cooling point by the direction its block temperature
//!   actually moved (right after a turn the block still goes the old way for a while);
//!   fitted together, the two directions give each parameter's hysteresis (heating minus
//!   cooling) as a term of its own ([`strapcal_procedures::thermal`], T1).
//! - A leg ends once the chamber's air is at its target and the block moved slower than
//!   `ramp_end_rate_c_per_min` over the last reading; a leg that has not ended after
//!   `ramp_max_windows_per_leg` windows aborts the run. After a leg whose target is in
//!   `ramp_soaks_c` the block is soaked there too: another comparison with the probe.
//! - Every `ramp_held_out_every`-th window only verifies.

use strapcal_drivers::Board;
use strapcal_drivers::chamber::Chamber;
use strapcal_drivers::rig::Rig;
use strapcal_procedures::thermal::Leg;

use super::channels::MonitorChannels;
use super::setpoint::{
    SetpointResult, TemperatureReading, Window, calibrate_here, read_temperatures,
};
use super::soak::{chamber_error, soak_at};
use crate::config::Config;
use crate::station::acquire::BoardContext;
use crate::station::channel_run::RunLog;
use crate::station::error::RunError;
use crate::station::progress::Progress;

/// A soak of the ramp method: where, how long, and the comparison with the probe there.
#[derive(Debug, Clone)]
pub struct RampSoak {
    /// The chamber setpoint, °C.
    pub setpoint_c: f64,
    /// Block time it took, s.
    pub soak_s: f64,
    /// The temperature sensors and the probe, soaked.
    pub reading: TemperatureReading,
    /// The block's temperature through the soak ([`super::soak::Soaked::trace_c`]).
    pub trace_c: Vec<f64>,
}

/// What a ramp run measured, in time order.
#[derive(Debug, Clone)]
pub struct RampResult {
    /// The calibration windows.
    pub windows: Vec<SetpointResult>,
    /// The soaks (the first where the run started).
    pub soaks: Vec<RampSoak>,
}

/// Runs the soak at the start, the legs of `thermal.ramp_path_c` and their soaks.
#[allow(clippy::too_many_arguments)]
pub async fn run_ramp(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    chamber: &mut dyn Chamber,
    config: &Config,
    monitor: &MonitorChannels,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<RampResult, RunError> {
    let t = &config.station.thermal;
    // The windows' sensor runs go forward and back (module docs).
    let mut window_config = config.clone();
    window_config.station.sensors.palindrome = true;
    let start = chamber
        .status()
        .await
        .map_err(chamber_error("ramp start", chamber.describe()))?;
    // The start: soaked where the air is (rounded to 0.1 °C, what a chamber accepts).
    let start_c = (start.air_c * 10.0).round() / 10.0;
    let mut out = RampResult {
        windows: Vec::new(),
        soaks: Vec::new(),
    };
    soak_here(
        board, ctx, chamber, config, start_c, monitor, progress, log, &mut out,
    )
    .await?;
    let mut from_c = start_c;
    for (leg_no, &target_c) in t.ramp_path_c.iter().enumerate() {
        let step = format!("ramp leg {} to {target_c} °C", leg_no + 1);
        chamber
            .set_setpoint(target_c, Some(t.ramp_rate_c_per_min))
            .await
            .map_err(chamber_error(&step, chamber.describe()))?;
        log.event(
            &step,
            None,
            "chamber",
            format!(
                "{}: {} from {from_c} °C to {target_c} °C at {} °C/min",
                chamber.describe(),
                if target_c > from_c {
                    "heating"
                } else {
                    "cooling"
                },
                t.ramp_rate_c_per_min
            ),
        );
        let mut windows = 0;
        loop {
            if windows == t.ramp_max_windows_per_leg {
                let status = chamber
                    .status()
                    .await
                    .map_err(chamber_error(&step, chamber.describe()))?;
                let last = out
                    .windows
                    .last()
                    .map_or(f64::NAN, |w| w.after.rate_c_per_min);
                return Err(RunError::Soak {
                    step,
                    message: format!(
                        "the leg has not ended after {windows} windows \
                         (thermal.ramp_max_windows_per_leg): chamber probe {:.2} °C for \
                         target {target_c} °C, block moving {last:+.3} °C/min (a leg ends \
                         below {} °C/min)",
                        status.air_c, t.ramp_end_rate_c_per_min
                    ),
                });
            }
            windows += 1;
            let index = out.windows.len();
            // Which way the block goes is known only afterwards: the window is a ramp
            // window (not a soak) now, heating or cooling by what its readings show.
            let label = format!("leg {} window {windows} ", leg_no + 1);
            let window = Window {
                label,
                setpoint_c: target_c,
                held_out: t.is_ramp_window_held_out(index),
                leg: Leg::Heating,
                soak_s: 0.0,
            };
            let mut result = calibrate_here(
                board,
                ctx,
                rig,
                chamber,
                &window_config,
                &window,
                monitor,
                progress,
                log,
            )
            .await?;
            // The direction over the sensor calibration (the palindrome's span).
            let moved_v = result.after.sensor_v[0] - result.between.sensor_v[0];
            result.leg = if moved_v * t.sensor_v_per_c.signum() >= 0.0 {
                Leg::Heating
            } else {
                Leg::Cooling
            };
            let rate = result.after.rate_c_per_min;
            log.event(
                &format!("{}temperatures", window.label),
                None,
                "ramp",
                format!(
                    "{:?}{}: block {:+.3} °C/min, probe {:.2} °C",
                    result.leg,
                    if result.held_out { " (held out)" } else { "" },
                    rate,
                    result.after.probe_c
                ),
            );
            let air_there = (result.after.probe_c - target_c).abs() <= t.setpoint_tolerance_c;
            out.windows.push(result);
            if air_there && rate.abs() < t.ramp_end_rate_c_per_min {
                break;
            }
        }
        if t.ramp_soaks_c.iter().any(|s| (s - target_c).abs() < 1e-9) {
            soak_here(
                board, ctx, chamber, config, target_c, monitor, progress, log, &mut out,
            )
            .await?;
        }
        from_c = target_c;
    }
    Ok(out)
}

/// Soaks at `setpoint_c` and compares the sensors with the probe there.
#[allow(clippy::too_many_arguments)]
async fn soak_here(
    board: &mut dyn Board,
    ctx: &BoardContext,
    chamber: &mut dyn Chamber,
    config: &Config,
    setpoint_c: f64,
    monitor: &MonitorChannels,
    progress: &dyn Progress,
    log: &mut RunLog,
    out: &mut RampResult,
) -> Result<(), RunError> {
    let soaked = soak_at(
        board, ctx, chamber, config, setpoint_c, monitor, progress, log,
    )
    .await?;
    let reading = read_temperatures(board, ctx, chamber, config, monitor, progress).await?;
    out.soaks.push(RampSoak {
        setpoint_c,
        soak_s: soaked.soak_s,
        reading,
        trace_c: soaked.trace_c,
    });
    Ok(())
}
