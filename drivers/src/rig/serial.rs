//! [`SerialRig`]: a motorized positioner / rate table on a serial port, speaking the
//! line-based ASCII protocol of `docs/rig.md`.
//!
//! One command line out, one reply line back, CR LF terminated:
//!
//! ```text
//!   host → rig                          rig → host
//!   ID?                                 ID <text>
//!   POS <roll_deg> <pitch_deg> <yaw_deg> OK          (intrinsic Z-Y-X, block ← NED)
//!   RATE <X|Y|Z> <deg_per_s>            OK
//!   STOP                                OK
//!   STATUS?                             STATUS MOVING | STATUS TURNING <axis> <deg_per_s>
//!                                       | STATUS SETTLED | STATUS ERROR <code>
//!   WAIT <timeout_ms>                   SETTLED
//!   any of them, on failure             ERR <code> <text>
//! ```
//!
//! [`open_serial_rig`] sends `ID?` at connect, so a wrong port fails there, naming the port
//! and what answered. [`Rig::stop`] sends `STOP` then `WAIT`: it returns once the table has
//! stopped.
//!
//! Errors: no reply within [`SerialRigSettings::answer_timeout`] → Timeout; `ERR 3` (not
//! settled) → Timeout; any other `ERR` → Nack; a reply that is not the expected one (or not
//! ASCII, or over 256 bytes) → Protocol; end of stream → Disconnected. Every message names the
//! command and the port. After a timeout or an unexpected reply the next command is preceded
//! by an `ID?` handshake that skips any late answer.
//!
//! Works over any async byte stream; [`open_serial_rig`] opens a serial port through the
//! same `serialport` bridge as the board ([`crate::transport::serial_bridge`]).

use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncReadExt, AsyncWrite, BufReader, DuplexStream};

use super::{BlockAxis, Orientation, RateCommand, Rig};
use crate::line_link::{LineLink, Refusal};
use crate::transport::serial_bridge;
use crate::{Error, ErrorKind, Result};

/// Longest reply line accepted, bytes (CR LF included).
pub const MAX_LINE_BYTES: u64 = 256;

/// Error code of `ERR 3`: not settled within the WAIT timeout.
pub const ERR_NOT_SETTLED: u16 = 3;

/// How to reach and wait for a serial positioner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialRigSettings {
    /// Baud rate, 8N1, no flow control (default 115200).
    pub baud: u32,
    /// How long a reply may take (default 2 s); WAIT gets `settle_timeout` on top.
    pub answer_timeout: Duration,
    /// How long a move or rate change may take to settle (default 120 s).
    pub settle_timeout: Duration,
}

impl Default for SerialRigSettings {
    fn default() -> Self {
        Self {
            baud: 115_200,
            answer_timeout: Duration::from_secs(2),
            settle_timeout: Duration::from_secs(120),
        }
    }
}

/// What `STATUS?` says (`docs/rig.md` §3.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RigStatus {
    /// `STATUS MOVING`: moving to a position, changing rate, or stopping after `STOP`.
    Moving,
    /// `STATUS TURNING <axis> <deg_per_s>`: turning steadily at the commanded rate.
    Turning {
        /// The block axis the table turns about.
        axis: BlockAxis,
        /// The commanded rate, °/s, right-handed about +axis.
        rate_deg_s: f64,
    },
    /// `STATUS SETTLED`: static at the commanded orientation.
    Settled,
    /// Faulted, with the positioner's error code.
    Error(u16),
}

/// Opens the serial port at `path` (8N1, no flow control) as a positioner and checks with
/// `ID?` that a positioner answers there (its text: [`SerialRig::identification`]).
///
/// Must be called inside a tokio runtime. A wrong port fails here rather than at the first
/// `POS`: Timeout if nothing answers within `answer_timeout`, Protocol (or Nack for an `ERR`
/// reply) naming the port and, escaped, what answered.
pub async fn open_serial_rig(
    path: &str,
    settings: &SerialRigSettings,
) -> Result<SerialRig<DuplexStream>> {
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
                format!(
                    "opening positioner port {path} at {} baud: {e}",
                    settings.baud
                ),
            )
        })?;
    // Input only, as for the board (crate::transport::open_serial): a flush of our output
    // side would discard what a previous host sent that the positioner has not yet read.
    let _ = port.clear(serialport::ClearBuffer::Input);
    let stream = serial_bridge(port, path)?;
    let mut rig = SerialRig::new(stream, format!("serial:{path}"), settings.clone());
    rig.identify().await.map_err(|e| {
        Error::new(
            e.kind(),
            format!(
                "opening positioner port {path}: no positioner answers there: {}",
                e.message()
            ),
        )
    })?;
    Ok(rig)
}

/// A positioner over any byte stream (see the module docs).
#[derive(Debug)]
pub struct SerialRig<S> {
    link: LineLink<S>,
    name: String,
    settings: SerialRigSettings,
    // The text of the last `ID` reply.
    identification: Option<String>,
}

impl<S> SerialRig<S>
where
    S: AsyncRead + AsyncWrite + Send,
{
    /// A positioner on `stream`; `name` for messages (`serial:/dev/ttyUSB1`).
    pub fn new(stream: S, name: impl Into<String>, settings: SerialRigSettings) -> Self {
        let name = name.into();
        Self {
            link: LineLink::new(
                stream,
                format!("positioner on {name}"),
                "docs/rig.md",
                settings.baud,
            ),
            name,
            settings,
            identification: None,
        }
    }

    /// `ID?` → the positioner's identification text.
    pub async fn identify(&mut self) -> Result<String> {
        let reply = self.transact("ID?", self.settings.answer_timeout).await?;
        let text = self.link.identification(&reply)?;
        self.identification = Some(text.clone());
        Ok(text)
    }

    /// The text of the last `ID` reply ([`open_serial_rig`] asks at connect).
    pub fn identification(&self) -> Option<&str> {
        self.identification.as_deref()
    }

    /// `STATUS?` → moving, turning steadily, settled or faulted.
    pub async fn status(&mut self) -> Result<RigStatus> {
        let reply = self
            .transact("STATUS?", self.settings.answer_timeout)
            .await?;
        let words: Vec<&str> = reply.split_ascii_whitespace().collect();
        let rate = |s: &str| s.parse::<f64>().ok().filter(|x| x.is_finite());
        match words.as_slice() {
            ["STATUS", "MOVING"] => Ok(RigStatus::Moving),
            ["STATUS", "SETTLED"] => Ok(RigStatus::Settled),
            ["STATUS", "TURNING", axis, deg_s] => match (BlockAxis::parse(axis), rate(deg_s)) {
                (Some(axis), Some(rate_deg_s)) => Ok(RigStatus::Turning { axis, rate_deg_s }),
                _ => Err(self.unexpected("STATUS?", &reply, "STATUS TURNING <X|Y|Z> <deg_per_s>")),
            },
            ["STATUS", "ERROR", code] => match code.parse() {
                Ok(code) => Ok(RigStatus::Error(code)),
                Err(_) => Err(self.unexpected("STATUS?", &reply, "STATUS ERROR <code>")),
            },
            _ => Err(self.unexpected(
                "STATUS?",
                &reply,
                "STATUS MOVING|TURNING <axis> <deg_per_s>|SETTLED|ERROR <code>",
            )),
        }
    }

    fn unexpected(&mut self, command: &str, reply: &str, expected: &str) -> Error {
        self.link.unexpected(command, reply, expected)
    }

    async fn expect_ok(&mut self, command: &str) -> Result<()> {
        let reply = self.transact(command, self.settings.answer_timeout).await?;
        if reply == "OK" {
            Ok(())
        } else {
            Err(self.unexpected(command, &reply, "OK"))
        }
    }

    /// Sends `command` and returns the first non-empty reply line that is not `ERR`.
    async fn transact(&mut self, command: &str, timeout: Duration) -> Result<String> {
        let reply = self.link.exchange(command, timeout).await?;
        let Some(refusal) = Refusal::parse(&reply) else {
            return Ok(reply);
        };
        let label = &self.link.label;
        Err(match refusal.code {
            Some(ERR_NOT_SETTLED) => Error::new(
                ErrorKind::Timeout,
                format!("{label} did not settle after `{command}`: {reply}"),
            ),
            Some(code) => Error::new(
                ErrorKind::Nack,
                format!("{label} refused `{command}`: ERR {code} {}", refusal.text),
            ),
            None => self.unexpected(command, &reply, "ERR <code> <text>"),
        })
    }
}

pub(crate) enum ReplyError {
    Io(std::io::Error),
    Closed,
    // Why, and the bytes received.
    Garbled(&'static str, Vec<u8>),
}

/// How many received bytes a message shows.
const SHOWN_BYTES: usize = 64;

/// Received bytes for a message: quoted, escaped (`\xNN`, `\r`, …), at most 64 bytes.
pub(crate) fn shown(bytes: &[u8]) -> String {
    let head = &bytes[..bytes.len().min(SHOWN_BYTES)];
    let more = if bytes.len() > SHOWN_BYTES {
        format!(" … ({} bytes)", bytes.len())
    } else {
        String::new()
    };
    format!("\"{}\"{more}", head.escape_ascii())
}

/// The next non-empty line, without its line ending. `bytes` holds what has been read of the
/// line so far (for a message when the caller gives up waiting).
pub(crate) async fn read_reply<R: AsyncRead + Unpin>(
    reader: &mut BufReader<R>,
    bytes: &mut Vec<u8>,
) -> Result<String, ReplyError> {
    loop {
        bytes.clear();
        let n = (&mut *reader)
            .take(MAX_LINE_BYTES)
            .read_until(b'\n', bytes)
            .await
            .map_err(ReplyError::Io)?;
        if n == 0 {
            return Err(ReplyError::Closed);
        }
        if bytes.last() != Some(&b'\n') {
            return Err(if n as u64 >= MAX_LINE_BYTES {
                ReplyError::Garbled("is longer than 256 bytes", std::mem::take(bytes))
            } else {
                ReplyError::Closed
            });
        }
        if !bytes
            .iter()
            .all(|b| b.is_ascii() && (*b >= 0x20 || b"\r\n\t".contains(b)))
        {
            return Err(ReplyError::Garbled(
                "is not printable ASCII",
                std::mem::take(bytes),
            ));
        }
        let text = String::from_utf8_lossy(bytes).trim().to_owned();
        if !text.is_empty() {
            return Ok(text);
        }
    }
}

#[async_trait]
impl<S> Rig for SerialRig<S>
where
    S: AsyncRead + AsyncWrite + Send,
{
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        let (roll, pitch, yaw) = orientation.euler_zyx_deg();
        self.expect_ok(&format!("POS {roll:.6} {pitch:.6} {yaw:.6}"))
            .await
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        let command = RateCommand::new(command.axis, command.rate_rad_s)?;
        let axis: BlockAxis = command.axis;
        self.expect_ok(&format!(
            "RATE {} {:.6}",
            axis.name(),
            command.rate_rad_s.to_degrees()
        ))
        .await
    }

    /// `STOP`, then `WAIT`: returns once the table has stopped (docs/rig.md §3.5), so the
    /// next step never starts while it decelerates.
    async fn stop(&mut self) -> Result<()> {
        self.expect_ok("STOP").await?;
        self.wait_settled().await
    }

    async fn wait_settled(&mut self) -> Result<()> {
        let wait = self.settings.settle_timeout;
        let command = format!("WAIT {}", wait.as_millis());
        let reply = self
            .transact(&command, wait + self.settings.answer_timeout)
            .await?;
        if reply == "SETTLED" {
            Ok(())
        } else {
            Err(self.unexpected(&command, &reply, "SETTLED"))
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
