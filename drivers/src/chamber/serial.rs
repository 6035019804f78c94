//! [`SerialChamber`]: a temperature chamber controller on a serial port, speaking the
//! line-based ASCII protocol of `docs/chamber.md`.
//!
//! One command line out, one reply line back, CR LF terminated:
//!
//! ```text
//!   host → chamber                     chamber → host
//!   ID?                                ID <text>
//!   LIMITS?                            LIMITS <min_c> <max_c> <max_ramp_c_per_min>
//!   PROBE?                             PROBE <u_c>
//!   SET <setpoint_c> [<c_per_min>]     OK
//!   STATUS?                            STATUS <air_c> <setpoint_c> <c_per_min|MAX>
//!                                             <IDLE|RAMPING|HOLDING> [ALARM <text>]
//!   STOP                               OK
//!   any of them, on failure            ERR <code> <text>
//! ```
//!
//! [`open_serial_chamber`] sends `ID?`, `LIMITS?` and `PROBE?` at connect, so a wrong port
//! fails there, naming the port and what answered. `set_setpoint` checks the stated limits
//! before sending `SET` (OutOfRange).
//!
//! Errors: no reply within [`SerialChamberSettings::answer_timeout`] → Timeout; `ERR 4` →
//! OutOfRange; `ERR 5` (refused while alarmed) and a `STATUS … ALARM <text>` →
//! ChamberAlarm; other `ERR` → Nack; a reply that is not the expected one (or not printable
//! ASCII, or over 256 bytes) → Protocol; end of stream → Disconnected. Every message names
//! the chamber's port and the command. After a timeout or an unexpected reply the next
//! command is preceded by an `ID?` handshake that skips any late answer (as `SerialRig`).

use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncWrite, DuplexStream};

use super::{Chamber, ChamberLimits, ChamberState, ChamberStatus, alarm_error};
use crate::line_link::{LineLink, Refusal};
use crate::transport::serial_bridge;
use crate::{Error, ErrorKind, Result};

/// `ERR 4`: out of range.
pub const ERR_OUT_OF_RANGE: u16 = 4;
/// `ERR 5`: refused while alarmed.
pub const ERR_ALARM: u16 = 5;

/// How to reach a serial chamber.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialChamberSettings {
    /// Baud rate, 8N1, no flow control (default 9600).
    pub baud: u32,
    /// How long a reply may take (default 2 s).
    pub answer_timeout: Duration,
}

impl Default for SerialChamberSettings {
    fn default() -> Self {
        Self {
            baud: 9600,
            answer_timeout: Duration::from_secs(2),
        }
    }
}

/// Opens the serial port at `path` (8N1, no flow control) as a chamber and checks with
/// `ID?` that a chamber answers there, then asks its `LIMITS?` and `PROBE?`.
///
/// Must be called inside a tokio runtime. A wrong port fails here: Timeout if nothing
/// answers within `answer_timeout`, Protocol (or Nack for an `ERR` reply) naming the port
/// and, escaped, what answered.
pub async fn open_serial_chamber(
    path: &str,
    settings: &SerialChamberSettings,
) -> Result<SerialChamber<DuplexStream>> {
    let port = serialport::new(path, settings.baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(Duration::from_millis(20))
        .open()
        .map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!("opening chamber port {path} at {} baud: {e}", settings.baud),
            )
        })?;
    // Input only (as the positioner): stale replies go, our unsent output stays.
    let _ = port.clear(serialport::ClearBuffer::Input);
    let stream = serial_bridge(port, path)?;
    let mut chamber = SerialChamber::new(stream, path, settings.clone());
    chamber.connect().await.map_err(|e| {
        Error::new(
            e.kind(),
            format!(
                "opening chamber port {path}: no chamber answers there: {}",
                e.message()
            ),
        )
    })?;
    Ok(chamber)
}

/// A chamber controller over any byte stream (see the module docs).
#[derive(Debug)]
pub struct SerialChamber<S> {
    link: LineLink<S>,
    name: String,
    settings: SerialChamberSettings,
    identification: Option<String>,
    limits: Option<ChamberLimits>,
    probe_u_c: Option<f64>,
}

impl<S> SerialChamber<S>
where
    S: AsyncRead + AsyncWrite + Send,
{
    /// A chamber on `stream`; `port` names it in messages (`serial chamber on <port>`).
    /// Nothing is sent yet: [`SerialChamber::connect`] (which [`open_serial_chamber`] calls)
    /// asks its identification, limits and probe uncertainty.
    pub fn new(stream: S, port: impl AsRef<str>, settings: SerialChamberSettings) -> Self {
        let name = format!("serial chamber on {}", port.as_ref());
        Self {
            link: LineLink::new(stream, name.clone(), "docs/chamber.md", settings.baud),
            name,
            settings,
            identification: None,
            limits: None,
            probe_u_c: None,
        }
    }

    /// `ID?`, `LIMITS?`, `PROBE?`: what is there and what it accepts.
    pub async fn connect(&mut self) -> Result<()> {
        self.identify().await?;
        self.ask_limits().await?;
        self.ask_probe_u().await?;
        Ok(())
    }

    /// `ID?` → the chamber's identification text.
    pub async fn identify(&mut self) -> Result<String> {
        let reply = self.transact("ID?").await?;
        let text = self.link.identification(&reply)?;
        self.identification = Some(text.clone());
        Ok(text)
    }

    /// The text of the last `ID` reply.
    pub fn identification(&self) -> Option<&str> {
        self.identification.as_deref()
    }

    /// `LIMITS?` → the setpoints and ramps the chamber accepts.
    pub async fn ask_limits(&mut self) -> Result<ChamberLimits> {
        let reply = self.transact("LIMITS?").await?;
        let words: Vec<&str> = reply.split_ascii_whitespace().collect();
        let limits = match words.as_slice() {
            ["LIMITS", lo, hi, ramp] => match (number(lo), number(hi), number(ramp)) {
                (Some(min_c), Some(max_c), Some(max_ramp_c_per_min))
                    if min_c <= max_c && max_ramp_c_per_min > 0.0 =>
                {
                    Some(ChamberLimits {
                        min_c,
                        max_c,
                        max_ramp_c_per_min,
                    })
                }
                _ => None,
            },
            _ => None,
        };
        match limits {
            Some(l) => {
                self.limits = Some(l);
                Ok(l)
            }
            None => Err(self.unexpected(
                "LIMITS?",
                &reply,
                "LIMITS <min_c> <max_c> <max_ramp_c_per_min> (min ≤ max, ramp > 0)",
            )),
        }
    }

    /// `PROBE?` → the reference probe's standard uncertainty, °C.
    pub async fn ask_probe_u(&mut self) -> Result<f64> {
        let reply = self.transact("PROBE?").await?;
        let words: Vec<&str> = reply.split_ascii_whitespace().collect();
        match words.as_slice() {
            ["PROBE", u] => match number(u).filter(|u| *u >= 0.0) {
                Some(u) => {
                    self.probe_u_c = Some(u);
                    Ok(u)
                }
                None => Err(self.unexpected("PROBE?", &reply, "PROBE <u_c> (u ≥ 0)")),
            },
            _ => Err(self.unexpected("PROBE?", &reply, "PROBE <u_c>")),
        }
    }

    /// `STATUS?` → what the chamber reports, an alarm included (not an error here; the
    /// trait's [`Chamber::status`] makes it one).
    pub async fn report(&mut self) -> Result<ChamberStatus> {
        if self.probe_u_c.is_none() {
            self.ask_probe_u().await?;
        }
        let reply = self.transact("STATUS?").await?;
        // `ALARM` as a word of its own: the rest of the line is its text.
        let (head, alarm) = match reply.split_once(" ALARM") {
            Some((head, text)) if text.is_empty() || text.starts_with([' ', '\t']) => {
                (head, Some(text.trim().to_owned()))
            }
            _ => (reply.as_str(), None),
        };
        let words: Vec<&str> = head.split_ascii_whitespace().collect();
        let parsed = match words.as_slice() {
            ["STATUS", air, setpoint, ramp, state] => {
                let ramp = match *ramp {
                    "MAX" => Some(None),
                    r => number(r).filter(|r| *r > 0.0).map(Some),
                };
                match (
                    number(air),
                    number(setpoint),
                    ramp,
                    ChamberState::parse(state),
                ) {
                    (Some(air_c), Some(setpoint_c), Some(ramp_c_per_min), Some(state)) => {
                        Some(ChamberStatus {
                            air_c,
                            probe_u_c: self.probe_u_c.unwrap_or(0.0),
                            setpoint_c,
                            ramp_c_per_min,
                            state,
                            alarm: alarm.clone(),
                        })
                    }
                    _ => None,
                }
            }
            _ => None,
        };
        match parsed {
            Some(status) if alarm.as_deref() != Some("") => Ok(status),
            _ => Err(self.unexpected(
                "STATUS?",
                &reply,
                "STATUS <air_c> <setpoint_c> <c_per_min|MAX> <IDLE|RAMPING|HOLDING> \
                 [ALARM <text>]",
            )),
        }
    }

    fn unexpected(&mut self, command: &str, reply: &str, expected: &str) -> Error {
        self.link.unexpected(command, reply, expected)
    }

    /// Sends `command`; the first non-empty reply line that is not `ERR`.
    async fn transact(&mut self, command: &str) -> Result<String> {
        let reply = self
            .link
            .exchange(command, self.settings.answer_timeout)
            .await?;
        let Some(refusal) = Refusal::parse(&reply) else {
            return Ok(reply);
        };
        let name = &self.name;
        let text = refusal.text;
        Err(match refusal.code {
            Some(ERR_ALARM) => alarm_error(name, text),
            Some(ERR_OUT_OF_RANGE) => Error::new(
                ErrorKind::OutOfRange,
                format!("{name} refused `{command}`: ERR 4 {text}"),
            ),
            Some(code) => Error::new(
                ErrorKind::Nack,
                format!("{name} refused `{command}`: ERR {code} {text}"),
            ),
            None => self.unexpected(command, &reply, "ERR <code> <text>"),
        })
    }

    async fn expect_ok(&mut self, command: &str) -> Result<()> {
        let reply = self.transact(command).await?;
        if reply == "OK" {
            Ok(())
        } else {
            Err(self.unexpected(command, &reply, "OK"))
        }
    }
}

/// A finite decimal number.
fn number(text: &str) -> Option<f64> {
    text.parse::<f64>().ok().filter(|x| x.is_finite())
}

/// The limits before `LIMITS?` was answered: anything finite (the chamber's own `ERR 4`
/// is then the only check).
const UNKNOWN_LIMITS: ChamberLimits = ChamberLimits {
    min_c: f64::MIN,
    max_c: f64::MAX,
    max_ramp_c_per_min: f64::MAX,
};

#[async_trait]
impl<S> Chamber for SerialChamber<S>
where
    S: AsyncRead + AsyncWrite + Send,
{
    fn describe(&self) -> String {
        self.name.clone()
    }

    /// The limits the chamber stated (`LIMITS?`, asked at connect).
    fn limits(&self) -> ChamberLimits {
        self.limits.unwrap_or(UNKNOWN_LIMITS)
    }

    /// Checks the stated limits (asking `LIMITS?` first if not yet known), then
    /// `SET <setpoint_c> [<ramp>]` with three decimals.
    async fn set_setpoint(&mut self, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()> {
        let limits = match self.limits {
            Some(l) => l,
            None => self.ask_limits().await?,
        };
        limits.check(&self.name, setpoint_c, ramp_c_per_min)?;
        let command = match ramp_c_per_min {
            Some(r) => format!("SET {setpoint_c:.3} {r:.3}"),
            None => format!("SET {setpoint_c:.3}"),
        };
        self.expect_ok(&command).await
    }

    async fn status(&mut self) -> Result<ChamberStatus> {
        let name = self.name.clone();
        self.report().await?.check_alarm(&name)
    }

    /// `STOP`: heating and cooling off.
    async fn stop(&mut self) -> Result<()> {
        self.expect_ok("STOP").await
    }
}
