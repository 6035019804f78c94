//! Which of a board's channels a thermal run watches, and how their nominal volts become
//! temperatures (before the sensors' calibration against the probe) and output trends.
//!
//! Positions are in [`BoardContext::channels`] order (what a stream hands over).

use crate::config::{Config, ThermalConfig};
use crate::station::acquire::BoardContext;
use crate::station::error::RunError;

/// A temperature outside this, °C, is not a block in a chamber: an open or shorted sensor.
pub const PLAUSIBLE_C: (f64, f64) = (-80.0, 150.0);

/// The output trends a soak watches, in [`MonitorChannels::proxies`] order and units.
pub const PROXY_NAMES: [&str; 6] = [
    "accel x (mg)",
    "accel y (mg)",
    "accel z (mg)",
    "gyro x (°/h)",
    "gyro y (°/h)",
    "gyro z (°/h)",
];

/// The watched channels of one board.
#[derive(Debug, Clone)]
pub struct MonitorChannels {
    /// Stream positions of the accelerometers' and the gyros' temperature sensors.
    pub temperature: [usize; 2],
    /// Their names.
    pub temperature_names: [String; 2],
    /// Stream positions of the accelerometers x, y, z, then the gyros x, y, z.
    pub sensors: [usize; 6],
    v_per_c: f64,
    offset_v: f64,
    mg_per_v: f64,
    deg_h_per_v: f64,
}

impl MonitorChannels {
    /// Finds the `[thermal]` temperature channels and the `[sensors]` channels among the
    /// calibrated ones, naming a missing one.
    pub fn new(ctx: &BoardContext, config: &Config) -> Result<Self, RunError> {
        let t = &config.station.thermal;
        let s = &config.station.sensors;
        let find = |name: &str, key: &str| {
            ctx.names
                .iter()
                .position(|n| n == name)
                .ok_or_else(|| RunError::BadData {
                    step: "thermal channels".into(),
                    message: format!(
                        "channel {name:?} ({key}) is not among the calibrated channels ({})",
                        ctx.names.join(", ")
                    ),
                })
        };
        let temperature = [
            find(
                &t.accel_temperature_channel,
                "thermal.accel_temperature_channel",
            )?,
            find(
                &t.gyro_temperature_channel,
                "thermal.gyro_temperature_channel",
            )?,
        ];
        let mut sensors = [0; 6];
        for (k, name) in s.accel_channels.iter().chain(&s.gyro_channels).enumerate() {
            if k < 6 {
                sensors[k] = find(
                    name,
                    if k < 3 {
                        "sensors.accel_channels"
                    } else {
                        "sensors.gyro_channels"
                    },
                )?;
            }
        }
        Ok(Self {
            temperature,
            temperature_names: [
                t.accel_temperature_channel.clone(),
                t.gyro_temperature_channel.clone(),
            ],
            sensors,
            v_per_c: t.sensor_v_per_c,
            offset_v: t.sensor_offset_v,
            mg_per_v: 1000.0 / s.accel_v_per_g,
            deg_h_per_v: 3600.0 / s.gyro_v_per_deg_s,
        })
    }

    /// The nominal temperature (°C) of temperature sensor `k` (0 accelerometers, 1 gyros)
    /// from its nominal volts, or why it is implausible (naming the channel).
    pub fn nominal_c(&self, k: usize, volts: &[f64]) -> Result<f64, String> {
        let v = volts[self.temperature[k]];
        let c = (v - self.offset_v) / self.v_per_c;
        if c.is_finite() && (PLAUSIBLE_C.0..=PLAUSIBLE_C.1).contains(&c) {
            Ok(c)
        } else {
            Err(format!(
                "temperature channel {} reads {v:.4} V = {c:.1} °C (nominal transfer), outside \
                 {} … {} °C: an open or shorted sensor",
                self.temperature_names[k], PLAUSIBLE_C.0, PLAUSIBLE_C.1
            ))
        }
    }

    /// The block temperature a soak watches: the accelerometers' sensor, nominal (both
    /// sensors must be plausible).
    pub fn block_c(&self, volts: &[f64]) -> Result<f64, String> {
        let block_c = self.nominal_c(0, volts)?;
        // The gyros' sensor is checked too: an open one must stop the run here.
        self.nominal_c(1, volts)?;
        Ok(block_c)
    }

    /// How many output trends a soak watches (six: three accelerometers in mg, three gyros
    /// in °/h).
    pub fn proxy_count(&self) -> usize {
        PROXY_NAMES.len()
    }

    /// The sensors' outputs in mg (accelerometers) and °/h (gyros), nominal scale.
    pub fn proxies(&self, volts: &[f64], out: &mut [f64]) {
        for (k, (&i, slot)) in self.sensors.iter().zip(out.iter_mut()).enumerate() {
            *slot = volts[i]
                * if k < 3 {
                    self.mg_per_v
                } else {
                    self.deg_h_per_v
                };
        }
    }

    /// The trend limits of [`Self::proxies`], per minute.
    pub fn trend_limits(&self, t: &ThermalConfig) -> Vec<f64> {
        let mut limits = vec![t.soak_max_accel_trend_mg_per_min; 3];
        limits.extend([t.soak_max_gyro_trend_deg_h_per_min; 3]);
        limits
    }
}
