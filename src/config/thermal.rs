//! The `[thermal]` section: the thermal calibration (`--procedure thermal`, docs/thermal.md):
//! the chamber setpoints (and which of them only verify), how a soak is detected, how long
//! the chamber may take, the temperature channels and the reference probe, and the model
//! fitted across temperature.
//!
//! Setpoints are checked against the operating ranges of the sensors (A-30 −40…+60 °C,
//! DNG-15 −50…+100 °C, method notes §1) when the configuration is loaded, so a plan that would
//! take a block out of its range is refused before anything starts.

use anyhow::bail;
use serde::{Deserialize, Serialize};

/// The accelerometers' operating range, °C.
pub const ACCEL_OPERATING_C: (f64, f64) = (-40.0, 60.0);
/// The gyros' (DNG-15) operating range, °C.
pub const GYRO_OPERATING_C: (f64, f64) = (-50.0, 100.0);

/// How the polynomial order of each parameter is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrderCriterion {
    /// The Bayesian information criterion over the distinct temperatures.
    Bic,
    /// Leave-one-temperature-out cross-validation.
    LeaveOneOut,
    /// No selection: every parameter at `max_order`.
    Fixed,
}

/// How the chamber takes the block through the range (docs/thermal.md, "Method").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThermalMethod {
    /// Soaked setpoints (`setpoints_c`), a full calibration at each.
    Soak,
    /// Heating and cooling legs along `ramp_path_c` at `ramp_rate_c_per_min`, calibrating
    /// continuously, each window indexed by the block's own temperature sensors.
    Ramp,
}

/// The `[thermal]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThermalConfig {
    /// Soak or ramp.
    pub method: ThermalMethod,
    /// Chamber setpoints in the order visited, °C.
    pub setpoints_c: Vec<f64>,
    /// Setpoints (among `setpoints_c`) whose calibration only verifies the model: left out of
    /// the fit, compensated residuals judged at them.
    pub held_out_c: Vec<f64>,
    /// Chamber ramp between setpoints, °C/min (0 = as fast as the chamber can).
    pub ramp_c_per_min: f64,
    /// Reference temperature T₀ of the polynomials, °C.
    pub t0_c: f64,
    /// Highest polynomial order tried per parameter (1–3).
    pub max_order: usize,
    /// How the order is chosen.
    pub order_criterion: OrderCriterion,
    /// Soak: the window over which the block temperature rate and the bias trends are
    /// fitted, s.
    pub soak_window_s: f64,
    /// Soak: the block temperature rate must be below this, °C/min.
    pub soak_max_rate_c_per_min: f64,
    /// Soak: every accelerometer's output trend must be below this, mg/min.
    pub soak_max_accel_trend_mg_per_min: f64,
    /// Soak: every gyro's output trend must be below this, (°/h)/min.
    pub soak_max_gyro_trend_deg_h_per_min: f64,
    /// Soak: the chamber's probe must also be within this of the setpoint, °C (a stable
    /// block at the wrong temperature has not reached the setpoint).
    pub setpoint_tolerance_c: f64,
    /// The longest a setpoint may take to soak; then the run is aborted, s.
    pub max_soak_s: f64,
    /// Sample rate while soaking, Hz.
    pub monitor_rate_hz: u32,
    /// How often the chamber is asked for its status while soaking, s of block time.
    pub status_interval_s: f64,
    /// The temperature channel next to the accelerometers.
    pub accel_temperature_channel: String,
    /// The temperature channel next to the gyros.
    pub gyro_temperature_channel: String,
    /// Nominal transfer of the temperature sensors (before their calibration against the
    /// probe), V/°C.
    pub sensor_v_per_c: f64,
    /// Nominal output of the temperature sensors at 0 °C, V.
    pub sensor_offset_v: f64,
    /// The chamber's reference probe: its standard uncertainty, °C (from its certificate;
    /// a serial chamber reports its own when it can).
    pub probe_u_c: f64,
    /// Ramp: the chamber air targets visited in order, °C; each move from the previous one
    /// (the first from where the run starts) is a heating or a cooling leg.
    pub ramp_path_c: Vec<f64>,
    /// Ramp: the air's rate on a leg, °C/min (> 0).
    pub ramp_rate_c_per_min: f64,
    /// Ramp: a leg ends once the air is at its target and the block moved slower than this
    /// over the last window, °C/min: the block has come close enough to the target.
    pub ramp_end_rate_c_per_min: f64,
    /// Ramp: every n-th calibration window only verifies the model (0 = none).
    pub ramp_held_out_every: usize,
    /// Ramp: the most calibration windows a leg may take; then the run is aborted (the
    /// chamber never got there, or the block never slowed down).
    pub ramp_max_windows_per_leg: usize,
    /// Ramp: path targets after whose leg the block is also soaked, and compared with the
    /// probe there (the run always soaks where it starts, too). Two or more distinct soak
    /// temperatures fit the sensors' transfer; with one, the offset is measured there and
    /// the slope is the nominal one with `sensor_slope_u_rel`.
    pub ramp_soaks_c: Vec<f64>,
    /// The temperature sensors' slope tolerance about `sensor_v_per_c`, relative (a
    /// one-soak calibration's slope uncertainty).
    pub sensor_slope_u_rel: f64,
}

impl Default for ThermalConfig {
    fn default() -> Self {
        Self {
            method: ThermalMethod::Soak,
            setpoints_c: vec![-40.0, -20.0, 0.0, 10.0, 25.0, 40.0, 60.0],
            held_out_c: vec![10.0],
            ramp_c_per_min: 2.0,
            t0_c: 25.0,
            max_order: 3,
            order_criterion: OrderCriterion::Fixed,
            soak_window_s: 600.0,
            soak_max_rate_c_per_min: 0.003,
            soak_max_accel_trend_mg_per_min: 0.002,
            soak_max_gyro_trend_deg_h_per_min: 0.02,
            setpoint_tolerance_c: 1.0,
            max_soak_s: 4.0 * 3600.0,
            monitor_rate_hz: 10,
            status_interval_s: 10.0,
            accel_temperature_channel: "t1".into(),
            gyro_temperature_channel: "t2".into(),
            sensor_v_per_c: 0.01,
            sensor_offset_v: 0.0,
            probe_u_c: 0.05,
            ramp_path_c: vec![-40.0, 60.0, 25.0],
            ramp_rate_c_per_min: 1.0,
            ramp_end_rate_c_per_min: 0.2,
            ramp_held_out_every: 4,
            ramp_max_windows_per_leg: 60,
            ramp_soaks_c: Vec::new(),
            sensor_slope_u_rel: 0.01,
        }
    }
}

impl ThermalConfig {
    /// The setpoints the model is fitted to, in visiting order.
    pub fn fit_setpoints_c(&self) -> impl Iterator<Item = f64> + '_ {
        self.setpoints_c
            .iter()
            .copied()
            .filter(|t| !self.is_held_out(*t))
    }

    /// Whether the setpoint `t_c` only verifies.
    pub fn is_held_out(&self, t_c: f64) -> bool {
        self.held_out_c.iter().any(|h| (h - t_c).abs() < 1e-9)
    }

    /// Errors name the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.setpoints_c.is_empty() {
            bail!("thermal.setpoints_c: empty (need the temperatures to calibrate at)");
        }
        let lo = ACCEL_OPERATING_C.0.max(GYRO_OPERATING_C.0);
        let hi = ACCEL_OPERATING_C.1.min(GYRO_OPERATING_C.1);
        for (i, &t) in self.setpoints_c.iter().enumerate() {
            if !t.is_finite() {
                bail!("thermal.setpoints_c[{i}] = {t} is not a temperature");
            }
            if !(lo..=hi).contains(&t) {
                bail!(
                    "thermal.setpoints_c[{i}] = {t} °C is outside the sensors' operating range \
                     (A-30 {} … {} °C, DNG-15 {} … {} °C): refused before anything starts",
                    ACCEL_OPERATING_C.0,
                    ACCEL_OPERATING_C.1,
                    GYRO_OPERATING_C.0,
                    GYRO_OPERATING_C.1
                );
            }
            if self.setpoints_c[..i].iter().any(|s| (s - t).abs() < 1e-9) {
                bail!("thermal.setpoints_c[{i}] = {t} °C is listed twice");
            }
        }
        for (i, &h) in self.held_out_c.iter().enumerate() {
            if !self.setpoints_c.iter().any(|s| (s - h).abs() < 1e-9) {
                bail!("thermal.held_out_c[{i}] = {h} °C is not one of thermal.setpoints_c");
            }
        }
        if !(1..=3).contains(&self.max_order) {
            bail!("thermal.max_order = {} must be 1, 2 or 3", self.max_order);
        }
        let fitted = self.fit_setpoints_c().count();
        if self.method == ThermalMethod::Soak && fitted < self.max_order + 2 {
            bail!(
                "thermal.setpoints_c: {fitted} fitted setpoint(s) cannot choose an order up to \
                 thermal.max_order = {} (need at least {})",
                self.max_order,
                self.max_order + 2
            );
        }
        if !(self.ramp_c_per_min.is_finite() && self.ramp_c_per_min >= 0.0) {
            bail!(
                "thermal.ramp_c_per_min = {} must be ≥ 0",
                self.ramp_c_per_min
            );
        }
        if !self.t0_c.is_finite() {
            bail!("thermal.t0_c = {} is not a temperature", self.t0_c);
        }
        for (key, v) in [
            ("soak_window_s", self.soak_window_s),
            ("soak_max_rate_c_per_min", self.soak_max_rate_c_per_min),
            (
                "soak_max_accel_trend_mg_per_min",
                self.soak_max_accel_trend_mg_per_min,
            ),
            (
                "soak_max_gyro_trend_deg_h_per_min",
                self.soak_max_gyro_trend_deg_h_per_min,
            ),
            ("setpoint_tolerance_c", self.setpoint_tolerance_c),
            ("max_soak_s", self.max_soak_s),
            ("status_interval_s", self.status_interval_s),
            ("sensor_v_per_c", self.sensor_v_per_c),
            ("probe_u_c", self.probe_u_c),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("thermal.{key} = {v} must be > 0");
            }
        }
        if self.max_soak_s < self.soak_window_s {
            bail!(
                "thermal.max_soak_s = {} is shorter than thermal.soak_window_s = {}: no setpoint \
                 could ever soak",
                self.max_soak_s,
                self.soak_window_s
            );
        }
        if !self.sensor_offset_v.is_finite() {
            bail!(
                "thermal.sensor_offset_v = {} must be finite",
                self.sensor_offset_v
            );
        }
        if !(1..=1000).contains(&self.monitor_rate_hz) {
            bail!(
                "thermal.monitor_rate_hz = {} must be in 1…1000",
                self.monitor_rate_hz
            );
        }
        if self.accel_temperature_channel.is_empty() || self.gyro_temperature_channel.is_empty() {
            bail!("thermal.accel_temperature_channel / gyro_temperature_channel: empty");
        }
        self.validate_ramp()
    }

    /// The ramp keys (checked whatever the method, so a file is valid for both).
    fn validate_ramp(&self) -> anyhow::Result<()> {
        let lo = ACCEL_OPERATING_C.0.max(GYRO_OPERATING_C.0);
        let hi = ACCEL_OPERATING_C.1.min(GYRO_OPERATING_C.1);
        if self.ramp_path_c.is_empty() {
            bail!("thermal.ramp_path_c: empty (need the temperatures to ramp between)");
        }
        for (i, &t) in self.ramp_path_c.iter().enumerate() {
            if !(t.is_finite() && (lo..=hi).contains(&t)) {
                bail!(
                    "thermal.ramp_path_c[{i}] = {t} °C is outside the sensors' operating range \
                     (A-30 {} … {} °C, DNG-15 {} … {} °C): refused before anything starts",
                    ACCEL_OPERATING_C.0,
                    ACCEL_OPERATING_C.1,
                    GYRO_OPERATING_C.0,
                    GYRO_OPERATING_C.1
                );
            }
            if i > 0 && (self.ramp_path_c[i - 1] - t).abs() < 1e-9 {
                bail!("thermal.ramp_path_c[{i}] = {t} °C repeats the point before it: no leg");
            }
        }
        for (i, &s) in self.ramp_soaks_c.iter().enumerate() {
            if !self.ramp_path_c.iter().any(|p| (p - s).abs() < 1e-9) {
                bail!("thermal.ramp_soaks_c[{i}] = {s} °C is not one of thermal.ramp_path_c");
            }
        }
        for (key, v) in [
            ("ramp_rate_c_per_min", self.ramp_rate_c_per_min),
            ("ramp_end_rate_c_per_min", self.ramp_end_rate_c_per_min),
            ("sensor_slope_u_rel", self.sensor_slope_u_rel),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("thermal.{key} = {v} must be > 0");
            }
        }
        if self.ramp_end_rate_c_per_min >= self.ramp_rate_c_per_min {
            bail!(
                "thermal.ramp_end_rate_c_per_min = {} must be below thermal.ramp_rate_c_per_min \
                 = {}: a leg would end before the block had moved",
                self.ramp_end_rate_c_per_min,
                self.ramp_rate_c_per_min
            );
        }
        if self.ramp_max_windows_per_leg == 0 {
            bail!("thermal.ramp_max_windows_per_leg = 0: no leg could be measured");
        }
        if self.ramp_held_out_every == 1 {
            bail!("thermal.ramp_held_out_every = 1 would hold every window out: none left to fit");
        }
        Ok(())
    }

    /// Whether ramp window `i` (0-based, counted over the whole run) only verifies.
    pub fn is_ramp_window_held_out(&self, i: usize) -> bool {
        self.ramp_held_out_every > 1 && (i + 1).is_multiple_of(self.ramp_held_out_every)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(edit: impl FnOnce(&mut ThermalConfig)) -> String {
        let mut c = ThermalConfig::default();
        edit(&mut c);
        c.validate().unwrap_err().to_string()
    }

    #[test]
    fn the_default_plan_is_valid_and_holds_one_setpoint_out() {
        let c = ThermalConfig::default();
        c.validate().unwrap();
        assert_eq!(c.fit_setpoints_c().count(), 6);
        assert!(c.is_held_out(10.0) && !c.is_held_out(25.0));
    }

    #[test]
    fn setpoints_outside_the_operating_ranges_are_refused_naming_the_key() {
        let e = refused(|c| c.setpoints_c.push(70.0));
        assert!(
            e.contains("thermal.setpoints_c[7] = 70") && e.contains("A-30"),
            "{e}"
        );
        let e = refused(|c| c.setpoints_c[1] = -45.0);
        assert!(e.contains("setpoints_c[1] = -45"), "{e}");
        let e = refused(|c| c.setpoints_c.push(f64::NAN));
        assert!(e.contains("not a temperature"), "{e}");
        let e = refused(|c| c.setpoints_c.push(25.0));
        assert!(e.contains("twice"), "{e}");
    }

    #[test]
    fn a_plan_too_thin_for_the_order_and_bad_numbers_are_refused() {
        let e = refused(|c| c.setpoints_c.truncate(4));
        assert!(e.contains("cannot choose an order"), "{e}");
        let e = refused(|c| c.held_out_c = vec![33.0]);
        assert!(e.contains("thermal.held_out_c[0] = 33"), "{e}");
        let e = refused(|c| c.max_order = 4);
        assert!(e.contains("thermal.max_order"), "{e}");
        let e = refused(|c| c.soak_window_s = 0.0);
        assert!(e.contains("thermal.soak_window_s"), "{e}");
        let e = refused(|c| c.max_soak_s = 10.0);
        assert!(e.contains("never soak") || e.contains("shorter"), "{e}");
        let e = refused(|c| c.monitor_rate_hz = 0);
        assert!(e.contains("thermal.monitor_rate_hz"), "{e}");
    }

    #[test]
    fn ramp_plans_outside_the_range_or_that_cannot_move_are_refused_naming_the_key() {
        let e = refused(|c| c.ramp_path_c.push(75.0));
        assert!(
            e.contains("thermal.ramp_path_c[3] = 75") && e.contains("A-30"),
            "{e}"
        );
        let e = refused(|c| c.ramp_path_c = vec![-40.0, -40.0]);
        assert!(e.contains("repeats"), "{e}");
        let e = refused(|c| c.ramp_soaks_c = vec![0.0]);
        assert!(e.contains("thermal.ramp_soaks_c[0] = 0"), "{e}");
        let e = refused(|c| c.ramp_end_rate_c_per_min = 2.0);
        assert!(e.contains("ramp_end_rate_c_per_min"), "{e}");
        let e = refused(|c| c.ramp_rate_c_per_min = 0.0);
        assert!(e.contains("thermal.ramp_rate_c_per_min = 0"), "{e}");
        let e = refused(|c| c.ramp_held_out_every = 1);
        assert!(e.contains("ramp_held_out_every"), "{e}");
        // A ramp plan needs no soak setpoints beyond the defaults' validity.
        let mut c = ThermalConfig {
            method: ThermalMethod::Ramp,
            ..ThermalConfig::default()
        };
        c.setpoints_c.truncate(1);
        c.held_out_c.clear();
        c.validate().unwrap();
        assert!(!c.is_ramp_window_held_out(0) && c.is_ramp_window_held_out(3));
    }
}
