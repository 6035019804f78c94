//! A simulated chamber controller speaking the line protocol of `docs/chamber.md`, so
//! [`crate::chamber::SerialChamber`] can be exercised over a real pseudo-terminal.
//!
//! [`answer`] is the sans-I/O interpreter over a [`SimChamber`]; [`serve_chamber_lines`]
//! runs it on any byte stream and [`PtyChamberServer`] on a pty (like
//! [`super::PtyPositionerServer`]). Time is the air's: the simulated block (or a test)
//! advances it.
//!
//! For tests: [`PtyChamberServer::reply_next_with`] answers the next command with given
//! bytes instead (garbage lines), [`PtyChamberServer::set_silent`] answers nothing, and
//! [`PtyChamberServer::drop_link`] closes the chamber's end (the host sees the port go
//! away); a [`crate::chamber::ChamberFaults::disconnect_at_s`] whose time has come drops the
//! link at the next command, unanswered.

use std::sync::{Arc, Mutex, MutexGuard};

use serialport::TTYPort;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, BufReader};
use tokio::task::JoinHandle;

use super::command_lines::{CommandLine, next_line};
use super::pty::{PtyEnd, open_pty};
use crate::chamber::SimChamber;
use crate::transport::LineFull;
use crate::{ErrorKind, Result};

/// The simulated chamber's identification (`ID?`).
pub const SIM_CHAMBER_ID: &str = "strapcal-sim-chamber 1.0";

/// The reply to one command line: `Some(line)` (without line ending), or `None` when the
/// chamber is gone (the link is to be dropped, unanswered).
pub fn answer(chamber: &mut SimChamber, line: &str) -> Option<String> {
    let words: Vec<&str> = line.split_ascii_whitespace().collect();
    let num = |s: &str| s.parse::<f64>().ok().filter(|x| x.is_finite());
    if chamber.is_disconnected() {
        return None;
    }
    let reply = match words.as_slice() {
        ["ID?"] => format!("ID {SIM_CHAMBER_ID}"),
        ["LIMITS?"] => {
            let l = chamber.chamber_limits();
            format!(
                "LIMITS {:.3} {:.3} {:.3}",
                l.min_c, l.max_c, l.max_ramp_c_per_min
            )
        }
        ["PROBE?"] => format!("PROBE {:.3}", chamber.probe_u_c()),
        ["SET", sp] | ["SET", sp, _] if num(sp).is_none() => {
            "ERR 2 SET takes a setpoint in deg C and an optional ramp in deg C/min".to_owned()
        }
        ["SET", _, r] if num(r).is_none() => {
            "ERR 2 SET takes a setpoint in deg C and an optional ramp in deg C/min".to_owned()
        }
        ["SET", sp, rest @ ..] if rest.len() <= 1 => {
            let ramp = rest.first().and_then(|r| num(r));
            match chamber.command(num(sp).unwrap_or(f64::NAN), ramp) {
                Ok(()) => "OK".to_owned(),
                Err(e) => return refused(chamber, &e),
            }
        }
        ["SET", ..] => {
            "ERR 2 SET takes a setpoint in deg C and an optional ramp in deg C/min".to_owned()
        }
        ["STATUS?"] => match chamber.report() {
            Ok(s) => {
                let ramp = s
                    .ramp_c_per_min
                    .map_or_else(|| "MAX".to_owned(), |r| format!("{r:.3}"));
                let alarm = s
                    .alarm
                    .map(|a| format!(" ALARM {}", chamber_text(&a)))
                    .unwrap_or_default();
                format!(
                    "STATUS {:.3} {:.3} {ramp} {}{alarm}",
                    s.air_c,
                    s.setpoint_c,
                    s.state.name()
                )
            }
            Err(e) => return refused(chamber, &e),
        },
        ["STOP"] => match chamber.halt() {
            Ok(()) => "OK".to_owned(),
            Err(e) => return refused(chamber, &e),
        },
        _ => format!(
            "ERR 1 unknown command \"{}\"",
            line.trim()
                .chars()
                .take(40)
                .collect::<String>()
                .escape_default()
        ),
    };
    Some(reply)
}

/// The `ERR` reply for what the chamber refused; `None` when it is gone.
fn refused(chamber: &SimChamber, e: &crate::Error) -> Option<String> {
    match e.kind() {
        ErrorKind::Disconnected => None,
        ErrorKind::ChamberAlarm => Some(format!(
            "ERR 5 {}",
            chamber_text(&chamber.alarm().unwrap_or_default())
        )),
        ErrorKind::OutOfRange => Some(format!("ERR 4 {}", chamber_text(e.message()))),
        _ => Some(format!("ERR 2 {}", chamber_text(e.message()))),
    }
}

/// Printable ASCII for a reply (docs/chamber.md §1): `°` becomes `deg `, anything else
/// outside 0x20–0x7E is escaped.
fn chamber_text(text: &str) -> String {
    text.replace('°', "deg ")
        .chars()
        .flat_map(|c| {
            if (' '..='~').contains(&c) {
                vec![c]
            } else {
                c.escape_default().collect()
            }
        })
        .collect()
}

/// What a test does to the server's link.
#[derive(Debug, Default)]
struct LinkFaults {
    // Bytes sent instead of the next reply.
    next_reply: Option<Vec<u8>>,
    silent: bool,
    // Every command line received.
    log: Vec<String>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `chamber` on `stream` until the host closes it, or the chamber is gone: one reply
/// line (CR LF) per command line; lines over 256 bytes are answered `ERR 2 line too long`.
pub async fn serve_chamber_lines<S>(
    chamber: Arc<Mutex<SimChamber>>,
    stream: S,
) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Send,
{
    serve(chamber, Arc::new(Mutex::new(LinkFaults::default())), stream).await
}

async fn serve<S>(
    chamber: Arc<Mutex<SimChamber>>,
    faults: Arc<Mutex<LinkFaults>>,
    stream: S,
) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Send,
{
    let (reader, mut writer) = tokio::io::split(stream);
    let mut reader = BufReader::new(reader);
    while let Some(line) = next_line(&mut reader).await? {
        let reply = match line {
            CommandLine::TooLong => Some("ERR 2 line too long".to_owned()),
            CommandLine::Text(line) => {
                let line = line.trim().to_owned();
                if line.is_empty() {
                    continue;
                }
                lock(&faults).log.push(line.clone());
                let reply = answer(&mut lock(&chamber), &line);
                match reply {
                    // The chamber is gone: close the link.
                    None => return Ok(()),
                    reply => reply,
                }
            }
        };
        let out = {
            let mut f = lock(&faults);
            if f.silent {
                None
            } else if let Some(bytes) = f.next_reply.take() {
                Some(bytes)
            } else {
                reply.map(|r| format!("{r}\r\n").into_bytes())
            }
        };
        if let Some(out) = out {
            writer.write_all(&out).await?;
            writer.flush().await?;
        }
    }
    Ok(())
}

/// A simulated chamber served on a pseudo-terminal until dropped.
pub struct PtyChamberServer {
    path: String,
    chamber: Arc<Mutex<SimChamber>>,
    faults: Arc<Mutex<LinkFaults>>,
    task: JoinHandle<std::io::Result<()>>,
    // Held open so the pty stays up between host connections.
    _slave: TTYPort,
}

impl PtyChamberServer {
    /// Creates a pty pair and serves `chamber` on it. Must be called inside a tokio runtime.
    pub fn start(chamber: SimChamber) -> Result<Self> {
        let PtyEnd {
            stream,
            path,
            slave,
        } = open_pty("chamber pty", LineFull::Wait)?;
        let chamber = Arc::new(Mutex::new(chamber));
        let faults = Arc::new(Mutex::new(LinkFaults::default()));
        let task = tokio::spawn(serve(Arc::clone(&chamber), Arc::clone(&faults), stream));
        Ok(Self {
            path,
            chamber,
            faults,
            task,
            _slave: slave,
        })
    }

    /// The path a host opens (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Looks at (or changes) the chamber.
    pub fn with_chamber<T>(&self, f: impl FnOnce(&mut SimChamber) -> T) -> T {
        f(&mut lock(&self.chamber))
    }

    /// Every command line received, in order.
    pub fn lines_received(&self) -> Vec<String> {
        lock(&self.faults).log.clone()
    }

    /// Answers the next command with `bytes` (sent as they are: add the CR LF for a line)
    /// instead of its reply; the command is still carried out.
    pub fn reply_next_with(&self, bytes: impl Into<Vec<u8>>) {
        lock(&self.faults).next_reply = Some(bytes.into());
    }

    /// Answers nothing (commands are still carried out) while `silent`.
    pub fn set_silent(&self, silent: bool) {
        lock(&self.faults).silent = silent;
    }

    /// Closes the chamber's end of the link now: the host's next read or write finds the
    /// port gone.
    pub fn drop_link(&self) {
        self.task.abort();
    }
}

impl Drop for PtyChamberServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chamber::ChamberFaults;
    use crate::mock::{AirHandle, AirSettings};

    #[test]
    fn commands_and_replies() {
        let air = AirHandle::new(AirSettings::default());
        let mut c = SimChamber::new(air.clone())
            .with_probe(0.0, 0)
            .with_faults(ChamberFaults {
                alarm_at: Some((10.0, "door open °".to_owned())),
                disconnect_at_s: Some(20.0),
                ..ChamberFaults::default()
            });
        let mut say = |line: &str| answer(&mut c, line);
        assert_eq!(say("ID?").unwrap(), "ID strapcal-sim-chamber 1.0");
        assert_eq!(say("LIMITS?").unwrap(), "LIMITS -70.000 180.000 5.000");
        assert_eq!(say("PROBE?").unwrap(), "PROBE 0.000");
        assert_eq!(say("STATUS?").unwrap(), "STATUS 25.000 25.000 MAX IDLE");
        assert_eq!(say("SET 40 2.5").unwrap(), "OK");
        assert_eq!(
            say("STATUS?").unwrap(),
            "STATUS 25.000 40.000 2.500 RAMPING"
        );
        assert!(say("SET 400").unwrap().starts_with("ERR 4 "));
        assert!(say("SET 40 50").unwrap().starts_with("ERR 4 "));
        assert!(say("SET x").unwrap().starts_with("ERR 2 "));
        assert!(say("SET 1 x").unwrap().starts_with("ERR 2 "));
        assert!(say("SET 1 2 3").unwrap().starts_with("ERR 2 "));
        assert!(say("SET").unwrap().starts_with("ERR 2 "));
        assert!(say("HEAT").unwrap().starts_with("ERR 1 "));
        air.advance_to(10.0);
        assert_eq!(
            say("STATUS?").unwrap().split(" ALARM ").nth(1),
            Some("door open deg ")
        );
        assert_eq!(say("SET 30").unwrap(), "ERR 5 door open deg ");
        assert_eq!(say("STOP").unwrap(), "OK");
        air.advance_to(20.0);
        assert_eq!(say("STATUS?"), None);
    }
}
