//! [`SimChamber`]: the controller of a simulated chamber, on its air ([`AirHandle`]).
//!
//! It only commands and reads the air: time is the simulated block's clock (the device the
//! air surrounds calls [`AirHandle::advance_to`]; a test may call it directly). So the state
//! it reports is the air at the latest simulated time.
//!
//! - The reference probe reads the air plus a constant probe error drawn (seeded) uniformly
//!   within ±`probe_u_c` ([`SimChamber::with_probe`]; default u = 0.1 °C, seed 0).
//! - Limits: the air's `min_c`, `max_c` and `max_ramp_c_per_min` ([`crate::mock::AirSettings`]).
//! - States: Idle (power-up, after stop); Ramping while the controller's target moves or the
//!   air is more than [`SimChamber::HOLD_BAND_C`] from the setpoint; Holding otherwise.
//! - `stop`: heating and cooling off; the air drifts back toward room temperature (the
//!   air's `initial_c`) at [`SimChamber::DRIFT_C_PER_MIN`] (or the chamber's fastest ramp if
//!   lower).
//!
//! Faults for tests ([`ChamberFaults`]): an alarm raised at a simulated time (latched; `set`
//! is refused with it, `stop` still works), a disconnect at a simulated time (every call then
//! fails as Disconnected; the pty server drops the link), and a heater limit (a stuck
//! chamber: the air never goes beyond it, whatever the setpoint, so the chamber ramps
//! forever).

use rand::prelude::*;

use super::{Chamber, ChamberLimits, ChamberState, ChamberStatus, alarm_error};
use crate::mock::AirHandle;
use crate::{Error, ErrorKind, Result};
use async_trait::async_trait;

/// How far a stuck chamber's air can go: it never goes below `min_air_c` or above
/// `max_air_c` (heating or cooling too weak), whatever the setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeaterLimit {
    /// The coldest the air gets, °C.
    pub min_air_c: f64,
    /// The warmest the air gets, °C.
    pub max_air_c: f64,
}

/// Faults to inject into a [`SimChamber`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChamberFaults {
    /// From this simulated time on (s), the chamber reports this alarm text (latched).
    pub alarm_at: Option<(f64, String)>,
    /// From this simulated time on (s), the chamber is gone (every call: Disconnected).
    pub disconnect_at_s: Option<f64>,
    /// The air never goes beyond these (a stuck chamber).
    pub heater_limit: Option<HeaterLimit>,
}

/// A simulated chamber controller on an [`AirHandle`] (see the module docs).
#[derive(Debug, Clone)]
pub struct SimChamber {
    air: AirHandle,
    name: String,
    probe_u_c: f64,
    probe_error_c: f64,
    faults: ChamberFaults,
    controlling: bool,
    setpoint_c: f64,
    ramp_c_per_min: Option<f64>,
}

impl SimChamber {
    /// The air within this of the setpoint (and the target there) is Holding, °C.
    pub const HOLD_BAND_C: f64 = 0.5;
    /// How fast the air drifts back to room temperature after `stop`, °C/min.
    pub const DRIFT_C_PER_MIN: f64 = 1.0;

    /// A controller on `air`, idle, probe u 0.1 °C (seed 0), named "simulated chamber".
    pub fn new(air: AirHandle) -> Self {
        let setpoint_c = air.snapshot().setpoint_c;
        Self {
            air,
            name: "simulated chamber".to_owned(),
            probe_u_c: 0.0,
            probe_error_c: 0.0,
            faults: ChamberFaults::default(),
            controlling: false,
            setpoint_c,
            ramp_c_per_min: None,
        }
        .with_probe(0.1, 0)
    }

    /// With a reference probe of standard uncertainty `probe_u_c` (°C, ≥ 0); its error is
    /// drawn from `seed`, uniformly within ±`probe_u_c`.
    pub fn with_probe(mut self, probe_u_c: f64, seed: u64) -> Self {
        let u = if probe_u_c.is_finite() {
            probe_u_c.abs()
        } else {
            0.0
        };
        self.probe_u_c = u;
        self.probe_error_c = if u > 0.0 {
            StdRng::seed_from_u64(seed ^ 0xC4A3_B0E5).random_range(-u..=u)
        } else {
            0.0
        };
        self
    }

    /// With faults injected.
    pub fn with_faults(mut self, faults: ChamberFaults) -> Self {
        self.faults = faults;
        self
    }

    /// Named `name` in messages.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// The air it controls.
    pub fn air(&self) -> &AirHandle {
        &self.air
    }

    /// The reference probe's error, °C (what its readings add to the air).
    pub fn probe_error_c(&self) -> f64 {
        self.probe_error_c
    }

    /// The reference probe's stated standard uncertainty, °C.
    pub fn probe_u_c(&self) -> f64 {
        self.probe_u_c
    }

    /// The chamber's limits (the air's settings).
    pub fn chamber_limits(&self) -> ChamberLimits {
        let s = self.air.settings();
        ChamberLimits {
            min_c: s.min_c,
            max_c: s.max_c,
            max_ramp_c_per_min: s.max_ramp_c_per_min,
        }
    }

    fn now_s(&self) -> f64 {
        self.air.snapshot().time_s
    }

    /// Whether the chamber is gone (a disconnect fault whose time has come).
    pub fn is_disconnected(&self) -> bool {
        self.faults
            .disconnect_at_s
            .is_some_and(|at| self.now_s() >= at)
    }

    /// The alarm text, once its time has come.
    pub fn alarm(&self) -> Option<String> {
        match &self.faults.alarm_at {
            Some((at, text)) if self.now_s() >= *at => Some(text.clone()),
            _ => None,
        }
    }

    fn check_link(&self) -> Result<()> {
        if self.is_disconnected() {
            return Err(Error::new(
                ErrorKind::Disconnected,
                format!(
                    "{}: the chamber went away at simulated time {:.1} s",
                    self.name,
                    self.faults.disconnect_at_s.unwrap_or(0.0)
                ),
            ));
        }
        Ok(())
    }

    /// Commands `setpoint_c` at `ramp_c_per_min`: limits checked (OutOfRange), refused
    /// while alarmed (ChamberAlarm), Disconnected once gone.
    pub fn command(&mut self, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()> {
        self.check_link()?;
        self.chamber_limits()
            .check(&self.name, setpoint_c, ramp_c_per_min)?;
        if let Some(text) = self.alarm() {
            return Err(alarm_error(&self.name, &text));
        }
        self.controlling = true;
        self.setpoint_c = setpoint_c;
        self.ramp_c_per_min = ramp_c_per_min;
        // A stuck chamber: the air's own setpoint never goes beyond what it can reach.
        let reachable = match self.faults.heater_limit {
            Some(l) => setpoint_c.clamp(l.min_air_c, l.max_air_c.max(l.min_air_c)),
            None => setpoint_c,
        };
        self.air.command(reachable, ramp_c_per_min);
        Ok(())
    }

    /// Heating and cooling off (Idle): the air drifts toward room temperature. Works while
    /// alarmed; Disconnected once gone.
    pub fn halt(&mut self) -> Result<()> {
        self.check_link()?;
        self.controlling = false;
        let s = self.air.settings();
        self.air.command(
            s.initial_c,
            Some(Self::DRIFT_C_PER_MIN.min(s.max_ramp_c_per_min)),
        );
        Ok(())
    }

    /// What the chamber reports now, the alarm included (not an error here); Disconnected
    /// once gone.
    pub fn report(&self) -> Result<ChamberStatus> {
        self.check_link()?;
        let air = self.air.snapshot();
        let state = if !self.controlling {
            ChamberState::Idle
        } else if air.target_c == self.setpoint_c
            && (air.air_c - self.setpoint_c).abs() <= Self::HOLD_BAND_C
        {
            ChamberState::Holding
        } else {
            ChamberState::Ramping
        };
        Ok(ChamberStatus {
            air_c: air.air_c + self.probe_error_c,
            probe_u_c: self.probe_u_c,
            setpoint_c: self.setpoint_c,
            ramp_c_per_min: self.ramp_c_per_min,
            state,
            alarm: self.alarm(),
        })
    }
}

#[async_trait]
impl Chamber for SimChamber {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn limits(&self) -> ChamberLimits {
        self.chamber_limits()
    }

    async fn set_setpoint(&mut self, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()> {
        self.command(setpoint_c, ramp_c_per_min)
    }

    async fn status(&mut self) -> Result<ChamberStatus> {
        self.report()?.check_alarm(&self.name)
    }

    async fn stop(&mut self) -> Result<()> {
        self.halt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::AirSettings;

    fn air() -> AirHandle {
        AirHandle::new(AirSettings {
            damping: 1.0,
            ..AirSettings::default()
        })
    }

    #[tokio::test]
    async fn ramps_to_a_setpoint_and_holds_reading_through_its_probe() {
        let air = air();
        let mut c = SimChamber::new(air.clone()).with_probe(0.2, 7);
        assert!(c.probe_error_c().abs() <= 0.2 && c.probe_error_c() != 0.0);
        assert_eq!(c.status().await.unwrap().state, ChamberState::Idle);
        c.set_setpoint(40.0, Some(5.0)).await.unwrap();
        air.advance_to(60.0);
        let s = c.status().await.unwrap();
        assert_eq!(s.state, ChamberState::Ramping);
        assert_eq!((s.setpoint_c, s.ramp_c_per_min), (40.0, Some(5.0)));
        air.advance_to(3600.0);
        let s = c.status().await.unwrap();
        assert_eq!(s.state, ChamberState::Holding);
        assert!((s.air_c - (40.0 + c.probe_error_c())).abs() < 1e-6, "{s:?}");
        assert_eq!(s.probe_u_c, 0.2);
        c.stop().await.unwrap();
        air.advance_to(7200.0);
        let s = c.status().await.unwrap();
        assert_eq!(s.state, ChamberState::Idle);
        assert!(s.air_c < 39.0, "drifting back to room: {s:?}");
    }

    #[tokio::test]
    async fn faults_alarm_disconnect_and_a_stuck_heater() {
        let air = air();
        let mut c = SimChamber::new(air.clone()).with_faults(ChamberFaults {
            alarm_at: Some((100.0, "overtemperature".to_owned())),
            disconnect_at_s: Some(200.0),
            heater_limit: Some(HeaterLimit {
                min_air_c: -10.0,
                max_air_c: 60.0,
            }),
        });
        c.set_setpoint(85.0, None).await.unwrap();
        air.advance_to(99.0);
        assert_eq!(c.status().await.unwrap().state, ChamberState::Ramping);
        air.advance_to(150.0);
        let e = c.status().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::ChamberAlarm);
        assert!(
            e.message().contains("simulated chamber") && e.message().contains("overtemperature")
        );
        let e = c.set_setpoint(20.0, None).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::ChamberAlarm);
        assert_eq!(
            c.report().unwrap().alarm.as_deref(),
            Some("overtemperature")
        );
        c.stop().await.unwrap();
        air.advance_to(200.0);
        assert_eq!(
            c.status().await.unwrap_err().kind(),
            ErrorKind::Disconnected
        );
        assert_eq!(c.stop().await.unwrap_err().kind(), ErrorKind::Disconnected);

        // Stuck: never above 60 °C, ramping for ever.
        let air = self::air();
        let mut c = SimChamber::new(air.clone()).with_faults(ChamberFaults {
            heater_limit: Some(HeaterLimit {
                min_air_c: -10.0,
                max_air_c: 60.0,
            }),
            ..ChamberFaults::default()
        });
        c.set_setpoint(85.0, None).await.unwrap();
        air.advance_to(20_000.0);
        let s = c.status().await.unwrap();
        assert_eq!(s.state, ChamberState::Ramping);
        assert_eq!(s.setpoint_c, 85.0);
        assert!(s.air_c < 60.5, "{s:?}");
    }
}
