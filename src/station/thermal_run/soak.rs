//! Soaking at one setpoint: command the chamber, then watch the block until it has settled —
//! its own temperature rate and every sensor's output trend below the `[thermal]`
//! thresholds (`procedures::thermal::soak`) — not for a fixed time.
//!
//! The chamber's probe must be within `thermal.setpoint_tolerance_c` of the setpoint too: a
//! block that settled at the wrong temperature has not soaked there.
//!
//! The board streams the temperature and sensor channels at `thermal.monitor_rate_hz` in
//! chunks of `thermal.status_interval_s`; after each chunk the chamber is asked for its status
//! (an alarm — `ErrorKind::ChamberAlarm` — or a lost chamber aborts the run, naming the
//! chamber). A setpoint that has not
//! soaked after `thermal.max_soak_s` of block time aborts the run too: the chamber never got
//! there, or the block never settled.

use strapcal_drivers::InputSource;
use strapcal_drivers::chamber::Chamber;
use strapcal_procedures::thermal::{SoakConfig, SoakDetector, SoakStatus};

use super::super::acquire::{BoardContext, Stream, stream};
use super::super::channel_run::RunLog;
use super::super::error::RunError;
use super::super::progress::Progress;
use super::channels::MonitorChannels;
use crate::config::Config;
use strapcal_drivers::Board;

/// How a setpoint's soak ended (it soaked; every other end is a [`RunError`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Soaked {
    /// Block time spent soaking, s.
    pub soak_s: f64,
    /// The block's temperature at the end (nominal transfer of the accelerometers' sensor), °C.
    pub block_c: f64,
    /// Its rate over the last window, °C/min.
    pub rate_c_per_min: f64,
    /// Its mean every `status_interval_s` through the soak (nominal, °C): the path a
    /// ramp's start soak took, which decides where the block's play starts
    /// (window_drift.rs).
    pub trace_c: Vec<f64>,
}

/// Commands `setpoint_c` and streams until the block has soaked there.
#[allow(clippy::too_many_arguments)]
pub async fn soak_at(
    board: &mut dyn Board,
    ctx: &BoardContext,
    chamber: &mut dyn Chamber,
    config: &Config,
    setpoint_c: f64,
    channels: &MonitorChannels,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<Soaked, RunError> {
    let t = &config.station.thermal;
    let step = format!("soak {setpoint_c} °C");
    let ramp = (t.ramp_c_per_min > 0.0).then_some(t.ramp_c_per_min);
    chamber
        .set_setpoint(setpoint_c, ramp)
        .await
        .map_err(chamber_error(&step, chamber.describe()))?;
    log.event(
        &step,
        None,
        "chamber",
        format!(
            "{}: setpoint {setpoint_c} °C, ramp {}",
            chamber.describe(),
            ramp.map_or("as fast as it can".to_owned(), |r| format!("{r} °C/min"))
        ),
    );
    let mut detector = SoakDetector::new(SoakConfig {
        window_s: t.soak_window_s,
        bins: SOAK_BINS,
        max_rate_c_per_min: t.soak_max_rate_c_per_min,
        max_bias_trend_per_min: channels.trend_limits(t),
        min_soak_s: 0.0,
    })
    .map_err(RunError::procedure(&step))?;
    board
        .configure(t.monitor_rate_hz, ctx.mask)
        .await
        .map_err(RunError::board(&step))?;
    let rate = f64::from(t.monitor_rate_hz);
    let chunk = ((t.status_interval_s * rate).round() as usize).max(1);
    let dt_s = 1.0 / rate;
    let mut time_s = 0.0;
    let mut proxies = vec![0.0; channels.proxy_count()];
    let mut block_c = f64::NAN;
    let mut trace_c = Vec::new();
    loop {
        let mut failure = None;
        let (mut sum_c, mut count) = (0.0, 0usize);
        stream(
            board,
            ctx,
            &Stream {
                step: &step,
                input: InputSource::Sensor,
                settle: 0,
                samples: chunk,
                max_lost_fraction: config.station.channels.max_lost_fraction,
            },
            progress,
            &mut |_, volts| {
                time_s += dt_s;
                block_c = match channels.block_c(volts) {
                    Ok(c) => c,
                    Err(e) => {
                        failure.get_or_insert(e);
                        return Ok(());
                    }
                };
                sum_c += block_c;
                count += 1;
                channels.proxies(volts, &mut proxies);
                detector
                    .push(time_s, block_c, &proxies)
                    .map(|_| ())
                    .map_err(RunError::procedure(&step))
            },
        )
        .await?;
        if let Some(message) = failure {
            return Err(RunError::BadData {
                step: step.clone(),
                message,
            });
        }
        if count > 0 {
            trace_c.push(sum_c / count as f64);
        }
        let status = chamber
            .status()
            .await
            .map_err(chamber_error(&step, chamber.describe()))?;
        let at_setpoint = (status.air_c - setpoint_c).abs() <= t.setpoint_tolerance_c;
        match detector.status() {
            SoakStatus::Soaked { trends, .. } if at_setpoint => {
                let rate_c_per_min = trends.temperature.rate_per_min;
                log.event(
                    &step,
                    None,
                    "soaked",
                    format!(
                        "soaked after {time_s:.0} s: block {block_c:.3} °C (nominal), rate \
                         {rate_c_per_min:+.4} °C/min, chamber probe {:.3} °C",
                        status.air_c
                    ),
                );
                return Ok(Soaked {
                    soak_s: time_s,
                    block_c,
                    rate_c_per_min,
                    trace_c,
                });
            }
            other if time_s >= t.max_soak_s => {
                return Err(RunError::Soak {
                    step,
                    message: format!(
                        "not soaked after {time_s:.0} s (thermal.max_soak_s = {}): chamber \
                         probe {:.2} °C, block {block_c:.2} °C (nominal) for setpoint \
                         {setpoint_c} °C; {}",
                        t.max_soak_s,
                        status.air_c,
                        describe(other)
                    ),
                });
            }
            _ => {}
        }
    }
}

/// Bins of the soak window (the detector's decimation).
const SOAK_BINS: usize = 60;

/// What a soak status says, for an operator.
fn describe(status: &SoakStatus) -> String {
    let trends = match status {
        SoakStatus::Filling {
            elapsed_s,
            window_s,
        } => return format!("window filling ({elapsed_s:.0} of {window_s:.0} s)"),
        SoakStatus::Settling { trends } | SoakStatus::Holding { trends, .. } => trends,
        SoakStatus::Soaked { trends, .. } => trends,
    };
    let mut out = format!(
        "block rate {:+.4} ± {:.4} °C/min (limit {})",
        trends.temperature.rate_per_min,
        trends.temperature.u_rate_per_min,
        trends.temperature.limit_per_min
    );
    for (i, b) in trends.biases.iter().enumerate().filter(|(_, b)| !b.within) {
        out.push_str(&format!(
            ", {} trend {:+.4} ± {:.4}/min (limit {})",
            super::channels::PROXY_NAMES[i],
            b.rate_per_min,
            b.u_rate_per_min,
            b.limit_per_min
        ));
    }
    out
}

/// Wraps a chamber's error at `step`.
pub fn chamber_error(
    step: &str,
    chamber: String,
) -> impl FnOnce(strapcal_drivers::Error) -> RunError {
    let step = step.to_owned();
    move |source| RunError::Chamber {
        step,
        chamber,
        source,
    }
}
