//! The [`Chamber`] trait: the temperature chamber a block is calibrated in (issue 13).
//!
//! A chamber is a rig part of its own, held by the station next to the [`crate::Rig`]
//! (a two-axis table inside a chamber is a rig and a chamber acting on one block). Three
//! implementations:
//! - [`SerialChamber`]: a chamber controller on a serial port, line-based ASCII protocol
//!   (`docs/chamber.md`), opened with [`open_serial_chamber`];
//! - [`PromptChamber`]: a manual chamber: the operator sets it and types the reference
//!   probe's reading (any `AsyncBufRead` + `AsyncWrite`, stdin/stdout by default);
//! - [`SimChamber`]: commands and reads a simulated chamber's air ([`crate::mock::AirHandle`]).
//!
//! # Contract
//!
//! ```text
//!   set_setpoint(c, ramp)   checks c and ramp against limits() (OutOfRange, before
//!                           anything is sent), then starts controlling toward c at ramp
//!                           °C/min (None: as fast as the chamber can); returns when the
//!                           command is accepted, not when the air is there
//!   status()                the reference probe's reading, the setpoint and the state;
//!                           an alarm reported by the chamber is Err(ChamberAlarm)
//!   stop()                  ends control: heating and cooling off, the air drifts toward
//!                           room temperature, state Idle. Answered even while alarmed
//!                           (it is what a station does on an alarm)
//! ```
//!
//! Errors: [`ErrorKind::ChamberAlarm`] (the chamber's alarm, naming the chamber and the
//! alarm text), [`ErrorKind::OutOfRange`] (a setpoint or ramp beyond the chamber's stated
//! limits, refused by the driver), [`ErrorKind::Disconnected`] (the link is gone, naming the
//! port), [`ErrorKind::Timeout`], [`ErrorKind::Protocol`], [`ErrorKind::Nack`],
//! [`ErrorKind::Aborted`] (the operator aborted a prompt), [`ErrorKind::InvalidInput`] (a
//! non-finite value).
//!
//! Units: °C, °C/min. Whether the air (and the block) has soaked is the station's
//! judgement from the readings; [`ChamberState::Holding`] only says the controller is at
//! its setpoint.

mod prompt;
mod serial;
mod sim;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

pub use prompt::{PromptChamber, PromptChamberSettings, TemperatureQuestion};
pub use serial::{SerialChamber, SerialChamberSettings, open_serial_chamber};
pub use sim::{ChamberFaults, HeaterLimit, SimChamber};

use crate::{Error, ErrorKind, Result};

/// What the chamber's controller is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChamberState {
    /// Not controlling: at power-up and after [`Chamber::stop`].
    Idle,
    /// Controlling, not yet at the setpoint (its target still moves, or the air is outside
    /// the chamber's hold band).
    Ramping,
    /// Controlling, at the setpoint (within the chamber's hold band).
    Holding,
}

impl ChamberState {
    /// `IDLE`, `RAMPING` or `HOLDING` (the wire spelling of `docs/chamber.md`).
    pub fn name(self) -> &'static str {
        match self {
            ChamberState::Idle => "IDLE",
            ChamberState::Ramping => "RAMPING",
            ChamberState::Holding => "HOLDING",
        }
    }

    /// Parses the wire spelling (upper case only).
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "IDLE" => Some(ChamberState::Idle),
            "RAMPING" => Some(ChamberState::Ramping),
            "HOLDING" => Some(ChamberState::Holding),
            _ => None,
        }
    }
}

/// What a chamber reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChamberStatus {
    /// The chamber's reference probe, °C (not the controller's own sensor).
    pub air_c: f64,
    /// The reference probe's standard uncertainty, °C (the chamber's stated value, or the
    /// operator's setting for a manual chamber).
    pub probe_u_c: f64,
    /// The commanded setpoint, °C (after `stop`: the last one commanded).
    pub setpoint_c: f64,
    /// The commanded ramp, °C/min (`None`: as fast as the chamber can).
    pub ramp_c_per_min: Option<f64>,
    /// Idle, ramping or holding.
    pub state: ChamberState,
    /// The chamber's alarm text. [`Chamber::status`] never returns `Ok` with an alarm (it is
    /// [`ErrorKind::ChamberAlarm`]); the drivers' non-failing reads (`SerialChamber::report`,
    /// `SimChamber::report`) fill it in for displays.
    pub alarm: Option<String>,
}

impl ChamberStatus {
    /// `Err(ChamberAlarm)` naming `chamber` and the alarm text if there is an alarm.
    pub fn check_alarm(self, chamber: &str) -> Result<Self> {
        match &self.alarm {
            Some(text) => Err(alarm_error(chamber, text)),
            None => Ok(self),
        }
    }
}

/// The alarm error: "<chamber> reports alarm: <text>".
pub(crate) fn alarm_error(chamber: &str, text: &str) -> Error {
    Error::new(
        ErrorKind::ChamberAlarm,
        format!("{chamber} reports alarm: {text}"),
    )
}

/// A chamber's stated limits: what it accepts as setpoint and ramp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChamberLimits {
    /// Lowest setpoint, °C.
    pub min_c: f64,
    /// Highest setpoint, °C.
    pub max_c: f64,
    /// The fastest ramp, °C/min.
    pub max_ramp_c_per_min: f64,
}

impl ChamberLimits {
    /// Checks a setpoint and ramp: non-finite → InvalidInput; outside
    /// [`min_c`, `max_c`], a ramp not above 0 or above `max_ramp_c_per_min` → OutOfRange.
    /// Messages name `chamber`, the value and the limit.
    pub fn check(&self, chamber: &str, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()> {
        if !setpoint_c.is_finite() || ramp_c_per_min.is_some_and(|r| !r.is_finite()) {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "{chamber}: setpoint {setpoint_c} °C, ramp {} must be finite",
                    ramp_text(ramp_c_per_min)
                ),
            ));
        }
        if setpoint_c < self.min_c || setpoint_c > self.max_c {
            return Err(Error::new(
                ErrorKind::OutOfRange,
                format!(
                    "{chamber}: setpoint {setpoint_c} °C is outside the chamber's range {} … {} °C \
                     (not sent)",
                    self.min_c, self.max_c
                ),
            ));
        }
        if let Some(r) = ramp_c_per_min
            && (r <= 0.0 || r > self.max_ramp_c_per_min)
        {
            return Err(Error::new(
                ErrorKind::OutOfRange,
                format!(
                    "{chamber}: ramp {r} °C/min is outside the chamber's range (0, {}] °C/min \
                     (not sent)",
                    self.max_ramp_c_per_min
                ),
            ));
        }
        Ok(())
    }
}

/// "2.5 °C/min" or "as fast as the chamber can".
pub(crate) fn ramp_text(ramp_c_per_min: Option<f64>) -> String {
    match ramp_c_per_min {
        Some(r) => format!("{r} °C/min"),
        None => "as fast as the chamber can".to_owned(),
    }
}

/// A temperature chamber (see the module docs for the contract).
#[async_trait]
pub trait Chamber: Send {
    /// Where the chamber is, for messages ("serial chamber on /dev/ttyUSB1",
    /// "manual chamber (prompt:stdin)", "simulated chamber").
    fn describe(&self) -> String;
    /// The setpoints and ramps the chamber accepts.
    fn limits(&self) -> ChamberLimits;
    /// Starts controlling toward `setpoint_c` at `ramp_c_per_min` (None: the chamber's
    /// fastest); OutOfRange before sending when beyond [`Chamber::limits`].
    async fn set_setpoint(&mut self, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()>;
    /// The reference probe's reading, setpoint and state; an alarm is Err(ChamberAlarm).
    async fn status(&mut self) -> Result<ChamberStatus>;
    /// Ends control (heating and cooling off, state Idle); works while alarmed.
    async fn stop(&mut self) -> Result<()>;
}

/// A boxed chamber is a chamber (chambers chosen at run time).
#[async_trait]
impl<C: Chamber + ?Sized> Chamber for Box<C> {
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn limits(&self) -> ChamberLimits {
        (**self).limits()
    }
    async fn set_setpoint(&mut self, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()> {
        (**self).set_setpoint(setpoint_c, ramp_c_per_min).await
    }
    async fn status(&mut self) -> Result<ChamberStatus> {
        (**self).status().await
    }
    async fn stop(&mut self) -> Result<()> {
        (**self).stop().await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::{AirHandle, AirSettings};

    #[test]
    fn limits_refuse_out_of_range_and_non_finite_values() {
        let l = ChamberLimits {
            min_c: -40.0,
            max_c: 85.0,
            max_ramp_c_per_min: 3.0,
        };
        assert!(l.check("c", 85.0, Some(3.0)).is_ok());
        assert!(l.check("c", -40.0, None).is_ok());
        let e = l.check("chamber X", 90.0, None).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::OutOfRange);
        assert!(
            e.message().contains("chamber X") && e.message().contains("90"),
            "{e}"
        );
        assert_eq!(
            l.check("c", 20.0, Some(5.0)).unwrap_err().kind(),
            ErrorKind::OutOfRange
        );
        assert_eq!(
            l.check("c", 20.0, Some(0.0)).unwrap_err().kind(),
            ErrorKind::OutOfRange
        );
        assert_eq!(
            l.check("c", f64::NAN, None).unwrap_err().kind(),
            ErrorKind::InvalidInput
        );
    }

    #[test]
    fn every_chamber_is_usable_as_a_trait_object() {
        fn boxed<C: Chamber + 'static>(c: C) -> Box<dyn Chamber> {
            Box::new(c)
        }
        let _ = boxed(SimChamber::new(AirHandle::new(AirSettings::default())));
        let _ = boxed(PromptChamber::new(
            tokio::io::BufReader::new(tokio::io::empty()),
            tokio::io::sink(),
            "prompt:test",
            PromptChamberSettings::default(),
        ));
        let (stream, _other) = tokio::io::duplex(64);
        let _ = boxed(SerialChamber::new(
            stream,
            "pipe",
            SerialChamberSettings::default(),
        ));
        fn is_chamber<C: Chamber>() {}
        is_chamber::<PromptChamber<tokio::io::BufReader<tokio::io::Stdin>, tokio::io::Stdout>>();
    }
}
