//! One calibration window: read the temperatures and the chamber's probe, calibrate the
//! channels and the sensors, read the temperatures again — at a soaked setpoint (the soak
//! method, [`calibrate_at`]) or wherever the block is on a ramp leg ([`calibrate_here`]).
//!
//! The steps recorded there carry the window's label in their names (`@-40 °C …`,
//! `heating 3 …`), and its sensor segments are numbered after the previous windows' (ids are
//! unique within a run).
//!
//! What a window yields is a [`SetpointResult`]: the channel estimates, the accelerometer
//! and gyro estimates (with the channel set's uncertainty, as a `full` run has them), and the
//! temperature sensors' nominal volts with the probe's reading before the channel
//! calibration, between it and the sensor calibration, and after, so each model is indexed
//! by the temperature over its own part and the drift there is in its uncertainty.

use strapcal_drivers::chamber::Chamber;
use strapcal_drivers::rig::Rig;
use strapcal_drivers::{Board, InputSource};
use strapcal_procedures::ChannelEstimate;
use strapcal_procedures::sensor::segments::SegmentMean;
use strapcal_procedures::sensor::{AccelEstimate, GyroEstimate};
use strapcal_procedures::stats::RunningStats;
use strapcal_procedures::thermal::Leg;

use super::channels::MonitorChannels;
use super::soak::{Soaked, chamber_error, soak_at};
use crate::config::Config;
use crate::station::acquire::{BoardContext, Stream, stream};
use crate::station::channel_run::{RunLog, run_channel_calibration};
use crate::station::error::RunError;
use crate::station::progress::Progress;
use crate::station::sensor_run::{Datasheet, SensorScope, run_sensors};

/// A temperature sensor's reading and the chamber probe's, at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemperatureReading {
    /// Mean nominal volts of the accelerometers' and the gyros' temperature sensor.
    pub sensor_v: [f64; 2],
    /// Standard uncertainty of those means (scatter/√n), V.
    pub sensor_u_v: [f64; 2],
    /// The accelerometers' sensor's rate over the reading (nominal transfer), °C/min.
    pub rate_c_per_min: f64,
    /// The chamber's reference probe, °C.
    pub probe_c: f64,
    /// Its standard uncertainty, °C.
    pub probe_u_c: f64,
}

/// What one calibration window produced.
#[derive(Debug, Clone)]
pub struct SetpointResult {
    /// The chamber setpoint (a ramp leg's target), °C.
    pub setpoint_c: f64,
    /// Whether it only verifies.
    pub held_out: bool,
    /// Soaked (with how its soak ended), or on a heating or cooling leg.
    pub leg: Leg,
    /// Block time its soak took, s (0 on a ramp).
    pub soak_s: f64,
    /// Before the channel calibration at it.
    pub before: TemperatureReading,
    /// Between the channel and the sensor calibration.
    pub between: TemperatureReading,
    /// After the sensor calibration.
    pub after: TemperatureReading,
    /// The channel estimates, in the board context's channel order.
    pub channels: Vec<ChannelEstimate>,
    /// The accelerometer estimate (channel uncertainty included).
    pub accel: AccelEstimate,
    /// The gyro estimate (channel uncertainty included).
    pub gyro: GyroEstimate,
    /// The sensor run's averaged segments (ids as the run numbered them within the window),
    /// with each segment's mean nominal volts of the two temperature sensors (`None` when
    /// the board streamed no temperatures with them): on a ramp, where each segment sits
    /// along the window's temperature span ([`super::window_drift`]).
    pub segments: Vec<(SegmentMean, Option<[f64; 2]>)>,
}

/// Calibrates at `setpoint_c`; the steps recorded there carry the setpoint in their names.
#[allow(clippy::too_many_arguments)]
pub async fn calibrate_at(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    chamber: &mut dyn Chamber,
    config: &Config,
    setpoint_c: f64,
    channels: &MonitorChannels,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<SetpointResult, RunError> {
    let held_out = config.station.thermal.is_held_out(setpoint_c);
    let soaked: Soaked = soak_at(
        board, ctx, chamber, config, setpoint_c, channels, progress, log,
    )
    .await?;
    let window = Window {
        label: format!("@{setpoint_c} °C "),
        setpoint_c,
        held_out,
        leg: Leg::Soak,
        soak_s: soaked.soak_s,
    };
    calibrate_here(
        board, ctx, rig, chamber, config, &window, channels, progress, log,
    )
    .await
}

/// Which window [`calibrate_here`] calibrates.
#[derive(Debug, Clone)]
pub struct Window {
    /// Prefixed to its steps' names ("@-40 °C ", "heating 3 ").
    pub label: String,
    /// The chamber setpoint (a ramp leg's target), °C.
    pub setpoint_c: f64,
    /// Only verifies.
    pub held_out: bool,
    /// Soak, heating or cooling.
    pub leg: Leg,
    /// Block time its soak took, s (0 on a ramp).
    pub soak_s: f64,
}

/// Calibrates where the block is now (soaked or on a ramp): temperatures, channels,
/// temperatures, sensors, temperatures.
#[allow(clippy::too_many_arguments)]
pub async fn calibrate_here(
    board: &mut dyn Board,
    ctx: &BoardContext,
    rig: &mut dyn Rig,
    chamber: &mut dyn Chamber,
    config: &Config,
    window: &Window,
    channels: &MonitorChannels,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<SetpointResult, RunError> {
    let before = read_temperatures(board, ctx, chamber, config, channels, progress).await?;
    let (m0, e0, s0) = (log.measurements.len(), log.events.len(), log.segments.len());
    // Segment ids are unique within a run: this setpoint's follow the previous ones'.
    let first_id = log
        .segments
        .iter()
        .map(|g| g.spec.id + 1)
        .max()
        .unwrap_or(0);
    let channel_out = run_channel_calibration(board, ctx, config, progress, log, None).await?;
    // The datasheet limits are stated for the reference conditions, which a setpoint is not
    // (even at T0 the block runs warmer than the air by its self-heating): the estimates are
    // recorded with their verdicts, the acceptance is procedure `full`'s.
    // On a ramp the verification limits do not hold either (Datasheet::RecordAll).
    let datasheet = if window.leg == Leg::Soak {
        Datasheet::RecordOnly
    } else {
        Datasheet::RecordAll
    };
    let between = read_temperatures(board, ctx, chamber, config, channels, progress).await?;
    let sensors = run_sensors(
        board,
        ctx,
        rig,
        config,
        &channel_out.coefficients,
        SensorScope::Both,
        datasheet,
        progress,
        log,
    )
    .await;
    let label = &window.label;
    for m in &mut log.measurements[m0..] {
        m.step.insert_str(0, label);
    }
    for e in &mut log.events[e0..] {
        e.step.insert_str(0, label);
    }
    for g in &mut log.segments[s0..] {
        g.spec.id += first_id;
    }
    let sensors = sensors?;
    let segments = sensors
        .means
        .iter()
        .map(|m| {
            let volts = log.segments[s0..]
                .iter()
                .find(|g| g.spec.id == m.spec.id + first_id)
                .and_then(|g| g.mean_temperature_v());
            (*m, volts)
        })
        .collect();
    let after = read_temperatures(board, ctx, chamber, config, channels, progress).await?;
    let (Some(accel), Some(gyro)) = (sensors.accel, sensors.gyro) else {
        return Err(RunError::BadData {
            step: format!("{label}sensors"),
            message: "the sensor run produced no accelerometer or no gyro estimate".into(),
        });
    };
    Ok(SetpointResult {
        setpoint_c: window.setpoint_c,
        held_out: window.held_out,
        leg: window.leg,
        soak_s: window.soak_s,
        before,
        between,
        after,
        channels: channel_out.estimates,
        accel,
        gyro,
        segments,
    })
}

/// Streams `thermal.status_interval_s` of the temperature sensors and reads the probe.
pub(super) async fn read_temperatures(
    board: &mut dyn Board,
    ctx: &BoardContext,
    chamber: &mut dyn Chamber,
    config: &Config,
    channels: &MonitorChannels,
    progress: &dyn Progress,
) -> Result<TemperatureReading, RunError> {
    let t = &config.station.thermal;
    const STEP: &str = "temperature reading";
    board
        .configure(t.monitor_rate_hz, ctx.mask)
        .await
        .map_err(RunError::board(STEP))?;
    let samples = ((t.status_interval_s * f64::from(t.monitor_rate_hz)).round() as usize).max(2);
    let mut stats = [RunningStats::new(), RunningStats::new()];
    let mut failure = None;
    // The rate: least squares of the nominal temperature on the sample time.
    let dt_s = 1.0 / f64::from(t.monitor_rate_hz);
    let (mut n, mut st, mut stt, mut sy, mut sty) = (0.0, 0.0, 0.0, 0.0, 0.0);
    stream(
        board,
        ctx,
        &Stream {
            step: STEP,
            input: InputSource::Sensor,
            settle: 0,
            samples,
            max_lost_fraction: config.station.channels.max_lost_fraction,
        },
        progress,
        &mut |_, volts| {
            for (k, w) in stats.iter_mut().enumerate() {
                match channels.nominal_c(k, volts) {
                    Err(e) => {
                        failure.get_or_insert(e);
                    }
                    Ok(c) if k == 0 => {
                        let time_s = n * dt_s;
                        (n, st, stt, sy, sty) = (
                            n + 1.0,
                            st + time_s,
                            stt + time_s * time_s,
                            sy + c,
                            sty + time_s * c,
                        );
                    }
                    Ok(_) => {}
                }
                w.push(volts[channels.temperature[k]]);
            }
            Ok(())
        },
    )
    .await?;
    if let Some(message) = failure {
        return Err(RunError::BadData {
            step: STEP.into(),
            message,
        });
    }
    let status = chamber
        .status()
        .await
        .map_err(chamber_error(STEP, chamber.describe()))?;
    let sxx = stt - st * st / n;
    let rate_c_per_s = if sxx > 0.0 {
        (sty - st * sy / n) / sxx
    } else {
        0.0
    };
    Ok(TemperatureReading {
        sensor_v: [stats[0].mean(), stats[1].mean()],
        sensor_u_v: [stats[0].std_error(), stats[1].std_error()],
        rate_c_per_min: 60.0 * rate_c_per_s,
        probe_c: status.air_c,
        probe_u_c: status.probe_u_c.max(t.probe_u_c),
    })
}
