//! The air of a simulated temperature chamber: the one state a simulated chamber (the
//! controller an operator or a station commands) and a simulated block inside it (which
//! feels the air) share.
//!
//! Time is the block's simulated clock: the device that holds an [`AirHandle`] calls
//! [`AirHandle::advance_to`] with its own time as it samples, so an hour of chamber time
//! passes in however long an hour of samples takes to generate. A chamber only reads and
//! commands.
//!
//! Dynamics (per [`AirSettings`]):
//!
//! ```text
//!     target(t)  moves toward the setpoint at ramp_c_per_min (or at max_ramp_c_per_min
//!                when no ramp is commanded); never faster than max_ramp_c_per_min
//!     air'' = ω²·(target − air) − 2ζω·air'          (second order: ω = 1/tau_s, ζ = damping)
//! ```
//!
//! ζ < 1 overshoots a step in the target: ζ = 0.7 (the default) by ≈ 4.6 %. With ζ = 1 the
//! air follows critically damped (no overshoot); `tau_s` sets how fast.

use std::sync::{Arc, Mutex, MutexGuard};

use serde::{Deserialize, Serialize};

/// How the simulated chamber's air behaves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AirSettings {
    /// Air temperature at power-up, °C.
    pub initial_c: f64,
    /// Time constant of the air's response to the controller's target, s.
    pub tau_s: f64,
    /// Damping ratio of that response (1 = no overshoot).
    pub damping: f64,
    /// The fastest the controller moves its target, °C/min.
    pub max_ramp_c_per_min: f64,
    /// Lowest setpoint the chamber accepts, °C.
    pub min_c: f64,
    /// Highest setpoint the chamber accepts, °C.
    pub max_c: f64,
}

impl Default for AirSettings {
    fn default() -> Self {
        Self {
            initial_c: 25.0,
            tau_s: 60.0,
            damping: 0.7,
            max_ramp_c_per_min: 5.0,
            min_c: -70.0,
            max_c: 180.0,
        }
    }
}

/// What the air is doing at the latest simulated time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AirSnapshot {
    /// Simulated time, s.
    pub time_s: f64,
    /// The air temperature, °C.
    pub air_c: f64,
    /// Its rate, °C/s.
    pub air_rate_c_per_s: f64,
    /// The controller's moving target, °C.
    pub target_c: f64,
    /// The commanded setpoint, °C.
    pub setpoint_c: f64,
    /// The commanded ramp, °C/min (`None`: as fast as the chamber can).
    pub ramp_c_per_min: Option<f64>,
}

#[derive(Debug)]
struct AirState {
    settings: AirSettings,
    time_s: f64,
    air_c: f64,
    rate_c_per_s: f64,
    target_c: f64,
    setpoint_c: f64,
    ramp_c_per_min: Option<f64>,
}

/// The shared air of one simulated chamber. Cloning gives another handle to the same air.
#[derive(Debug, Clone)]
pub struct AirHandle {
    shared: Arc<Mutex<AirState>>,
}

/// The integration step of [`AirHandle::advance_to`], s (≪ `tau_s`).
const STEP_S: f64 = 0.5;

impl AirHandle {
    /// Air at `settings.initial_c`, at rest, setpoint there too, at time 0.
    pub fn new(settings: AirSettings) -> Self {
        Self {
            shared: Arc::new(Mutex::new(AirState {
                settings,
                time_s: 0.0,
                air_c: settings.initial_c,
                rate_c_per_s: 0.0,
                target_c: settings.initial_c,
                setpoint_c: settings.initial_c,
                ramp_c_per_min: None,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, AirState> {
        // Every write leaves the state consistent, so a poisoned lock is still usable.
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The settings the air was made with.
    pub fn settings(&self) -> AirSettings {
        self.lock().settings
    }

    /// Commands a new setpoint, reached at `ramp_c_per_min` (limited to the chamber's
    /// maximum; `None` = the maximum). The setpoint is clamped to the chamber's range: a
    /// chamber's protocol refuses out-of-range values before they get here.
    pub fn command(&self, setpoint_c: f64, ramp_c_per_min: Option<f64>) {
        let mut s = self.lock();
        let (lo, hi) = (s.settings.min_c, s.settings.max_c);
        if setpoint_c.is_finite() {
            s.setpoint_c = setpoint_c.clamp(lo, hi);
        }
        s.ramp_c_per_min = ramp_c_per_min.filter(|r| r.is_finite() && *r > 0.0);
    }

    /// Integrates the air up to simulated time `time_s` (no-op for a time not after the
    /// latest). Called by the device the air surrounds.
    pub fn advance_to(&self, time_s: f64) {
        let mut s = self.lock();
        // Also refuses NaN.
        if time_s.is_nan() || time_s <= s.time_s {
            return;
        }
        let max_ramp = s.settings.max_ramp_c_per_min.abs();
        let ramp_c_per_s = s.ramp_c_per_min.unwrap_or(max_ramp).min(max_ramp) / 60.0;
        let omega = 1.0 / s.settings.tau_s.max(1e-3);
        let zeta = s.settings.damping.max(0.0);
        while s.time_s < time_s {
            let dt = (time_s - s.time_s).min(STEP_S);
            let gap = s.setpoint_c - s.target_c;
            let step = ramp_c_per_s * dt;
            s.target_c = if gap.abs() <= step {
                s.setpoint_c
            } else {
                s.target_c + step.copysign(gap)
            };
            // Semi-implicit Euler: stable for dt·ω ≪ 1.
            let accel =
                omega * omega * (s.target_c - s.air_c) - 2.0 * zeta * omega * s.rate_c_per_s;
            s.rate_c_per_s += accel * dt;
            s.air_c += s.rate_c_per_s * dt;
            s.time_s += dt;
        }
    }

    /// The air now (at the latest time a device advanced it to).
    pub fn snapshot(&self) -> AirSnapshot {
        let s = self.lock();
        AirSnapshot {
            time_s: s.time_s,
            air_c: s.air_c,
            air_rate_c_per_s: s.rate_c_per_s,
            target_c: s.target_c,
            setpoint_c: s.setpoint_c,
            ramp_c_per_min: s.ramp_c_per_min,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_reached_with_the_documented_overshoot_and_ramp_limit() {
        let air = AirHandle::new(AirSettings {
            max_ramp_c_per_min: 1e6,
            ..AirSettings::default()
        });
        air.command(35.0, None);
        let mut peak: f64 = 25.0;
        for k in 1..=2000 {
            air.advance_to(f64::from(k));
            peak = peak.max(air.snapshot().air_c);
        }
        let end = air.snapshot();
        assert!((end.air_c - 35.0).abs() < 1e-3, "{end:?}");
        // ζ = 0.7: overshoot e^(−πζ/√(1−ζ²)) = 4.6 % of the 10 °C step.
        let overshoot = (peak - 35.0) / 10.0;
        assert!((overshoot - 0.046).abs() < 0.005, "overshoot {overshoot}");

        // A commanded ramp: the target moves at 1 °C/min.
        air.command(25.0, Some(1.0));
        air.advance_to(2000.0 + 300.0);
        let s = air.snapshot();
        assert!((s.target_c - 30.0).abs() < 1e-9, "{s:?}");
        // The air lags the target by ≈ 2ζτ·rate = 1.4 °C at 1 °C/min, behind it.
        assert!(s.air_c > s.target_c && s.air_c - s.target_c < 2.0, "{s:?}");
    }

    #[test]
    fn setpoints_clamp_to_the_range_and_time_never_runs_back() {
        let air = AirHandle::new(AirSettings::default());
        air.command(1000.0, Some(f64::NAN));
        assert_eq!(air.snapshot().setpoint_c, 180.0);
        assert_eq!(air.snapshot().ramp_c_per_min, None);
        air.advance_to(10.0);
        let t = air.snapshot();
        air.advance_to(5.0);
        assert_eq!(air.snapshot(), t);
    }
}
