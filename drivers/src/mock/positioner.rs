//! A simulated motorized positioner / rate table speaking the line protocol of `docs/rig.md`,
//! so [`crate::rig::SerialRig`] can be exercised over a real pseudo-terminal.
//!
//! [`SimPositioner`] is the sans-I/O command interpreter; [`serve_lines`] runs it on any byte
//! stream and [`PtyPositionerServer`] on a pty (like [`super::PtyBoardServer`]). With
//! [`SimPositioner::drive`] it moves a simulated block through a [`MotionHandle`], so a whole
//! procedure can run with the board on one pty and the rig on another.
//!
//! Motion model: a POS or RATE command starts a move; the positioner reports MOVING to the
//! first `STATUS?` after it and is settled from then on, or at once on `WAIT` (no wall-clock
//! timing, so tests never depend on speed). The motion state is applied to the block when
//! the move settles.
//!
//! Protocol states (`docs/rig.md` §3.3): `STATUS?` answers `STATUS MOVING` while a move, a
//! rate change or the stop after `STOP` is under way, `STATUS TURNING <axis> <deg_per_s>`
//! when turning steadily at the commanded rate, `STATUS SETTLED` at rest at the commanded
//! orientation and `STATUS ERROR <code>` while faulted; `WAIT` answers `SETTLED` (at once
//! if already settled), and while faulted `ERR <code>`, as POS and RATE then do.
//!
//! Disturbances: [`SimPositioner::with_vibration_on_moves`] makes chosen POS moves vibrate,
//! like [`crate::rig::SimRig::with_vibration_on_moves`].

use std::sync::{Arc, Mutex, MutexGuard};

use serialport::TTYPort;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, BufReader};

use tokio::task::JoinHandle;

use super::command_lines::{CommandLine, next_line};
use super::motion::{MotionHandle, MotionSite, MotionState};
use super::pty::{PtyEnd, open_pty};
use super::table::TableImperfections;
use crate::Result;
use crate::rig::{BlockAxis, Orientation, RateCommand};
use crate::transport::LineFull;

/// Faults to inject into the simulated positioner.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PositionerFaults {
    /// Answer nothing at all.
    pub silent: bool,
    /// Answer every command with this line instead of the proper reply.
    pub reply_with: Option<String>,
    /// A motor fault with this code: `STATUS ERROR <code>`; `POS`, `RATE` and `WAIT` answer
    /// `ERR <code> motor fault` (`STOP`, `ID?` and `STATUS?` are still answered).
    pub motor_fault: Option<u16>,
    /// A spurious line sent once, after the next reply (like a late answer).
    pub extra_line: Option<String>,
}

/// The simulated positioner's state and command interpreter.
#[derive(Debug)]
pub struct SimPositioner {
    orientation: Orientation,
    rate: Option<RateCommand>,
    moving: bool,
    max_rate_deg_s: f64,
    faults: PositionerFaults,
    block: Option<(MotionHandle, MotionSite)>,
    log: Vec<String>,
    moves_made: usize,
    // Which accepted POS commands vibrate (0-based), rms m/s², rms rad/s.
    vibration: Option<(Vec<usize>, f64, f64)>,
    // Vibration of the current command (rms m/s², rms rad/s).
    current_vibration: (f64, f64),
}

impl Default for SimPositioner {
    fn default() -> Self {
        Self::new()
    }
}

impl SimPositioner {
    /// A settled positioner holding the block level, Z up, X north; rates up to 500 °/s.
    pub fn new() -> Self {
        Self {
            orientation: Orientation::z_up_x_north(),
            rate: None,
            moving: false,
            max_rate_deg_s: 500.0,
            faults: PositionerFaults::default(),
            block: None,
            log: Vec::new(),
            moves_made: 0,
            vibration: None,
            current_vibration: (0.0, 0.0),
        }
    }

    /// With a disturbance: the k-th accepted POS command (counted from 0, see
    /// [`SimPositioner::moves_made`]) with k in `moves` settles into a static state with
    /// vibration of `vibration_rms_mps2` and `vibration_rms_rad_s` rms per axis
    /// ([`MotionState::vibration_rms_mps2`]), until the next POS, RATE or STOP.
    pub fn with_vibration_on_moves(
        mut self,
        moves: Vec<usize>,
        vibration_rms_mps2: f64,
        vibration_rms_rad_s: f64,
    ) -> Self {
        self.vibration = Some((moves, vibration_rms_mps2, vibration_rms_rad_s));
        self
    }

    /// How many POS commands have been accepted.
    pub fn moves_made(&self) -> usize {
        self.moves_made
    }

    /// With faults injected.
    pub fn with_faults(mut self, faults: PositionerFaults) -> Self {
        self.faults = faults;
        self
    }

    /// Moves a simulated block: each settled move sets `handle`'s state for `site`.
    pub fn drive(mut self, handle: MotionHandle, site: MotionSite) -> Self {
        self.block = Some((handle, site));
        self
    }

    /// The orientation last commanded.
    pub fn orientation(&self) -> Orientation {
        self.orientation
    }

    /// The rate being turned at, if any.
    pub fn rate(&self) -> Option<RateCommand> {
        self.rate
    }

    /// Every command line received, in order.
    pub fn log(&self) -> &[String] {
        &self.log
    }

    fn settle(&mut self) {
        if !self.moving {
            return;
        }
        self.moving = false;
        if let Some((handle, site)) = &self.block {
            let c = self.orientation.c_block_from_ned();
            let state = match self.rate {
                Some(r) => MotionState::turning(
                    &c,
                    &r.rate_vector_block_rad_s(),
                    site,
                    TableImperfections::default(),
                ),
                None => MotionState::resting(&c, site),
            };
            let (rms_mps2, rms_rad_s) = self.current_vibration;
            handle.set(state.with_vibration(rms_mps2, rms_rad_s));
        }
    }

    /// The reply lines to one command line (without line endings): usually one, none if
    /// silent, two with [`PositionerFaults::extra_line`].
    pub fn handle_line(&mut self, line: &str) -> Vec<String> {
        let line = line.trim();
        self.log.push(line.to_owned());
        if self.faults.silent {
            return Vec::new();
        }
        let reply = self.interpret(line);
        let mut lines = vec![self.faults.reply_with.clone().unwrap_or(reply)];
        lines.extend(self.faults.extra_line.take());
        lines
    }

    fn interpret(&mut self, line: &str) -> String {
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        let num = |s: &str| s.parse::<f64>().ok().filter(|x| x.is_finite());
        let fault = self.faults.motor_fault;
        match words.as_slice() {
            // Faulted: no new motion (docs/rig.md §3.3).
            ["POS", _, _, _] | ["RATE", _, _] if fault.is_some() => {
                format!("ERR {} motor fault", fault.unwrap_or(5))
            }
            ["ID?"] => "ID strapcal-sim-positioner 1.0".to_owned(),
            ["POS", r, p, y] => match (num(r), num(p), num(y)) {
                (Some(r), Some(p), Some(y)) => match Orientation::from_euler_zyx_deg(r, p, y) {
                    Ok(o) => {
                        self.orientation = o;
                        self.rate = None;
                        self.moving = true;
                        let k = self.moves_made;
                        self.moves_made += 1;
                        self.current_vibration = match &self.vibration {
                            Some((moves, mps2, rad_s)) if moves.contains(&k) => (*mps2, *rad_s),
                            _ => (0.0, 0.0),
                        };
                        "OK".to_owned()
                    }
                    Err(_) => "ERR 2 bad angles".to_owned(),
                },
                _ => "ERR 2 POS takes three finite angles in degrees".to_owned(),
            },
            ["RATE", axis, rate] => match (BlockAxis::parse(axis), num(rate)) {
                (Some(_), Some(r)) if r.abs() > self.max_rate_deg_s => {
                    format!("ERR 4 rate {r} deg/s beyond {} deg/s", self.max_rate_deg_s)
                }
                (Some(axis), Some(r)) => {
                    let was_turning = self.rate.is_some();
                    self.rate = (r != 0.0).then_some(RateCommand {
                        axis,
                        rate_rad_s: r.to_radians(),
                    });
                    // RATE 0 at rest is no move (docs/rig.md §3.3), as STOP at rest.
                    let vibrating = self.current_vibration != (0.0, 0.0);
                    if was_turning || self.rate.is_some() || vibrating {
                        self.moving = true;
                    }
                    self.current_vibration = (0.0, 0.0);
                    "OK".to_owned()
                }
                _ => "ERR 2 RATE takes an axis X|Y|Z and a rate in deg/s".to_owned(),
            },
            ["POS", ..] => "ERR 2 POS takes three finite angles in degrees".to_owned(),
            ["RATE", ..] => "ERR 2 RATE takes an axis X|Y|Z and a rate in deg/s".to_owned(),
            ["STOP"] => {
                let vibrating = self.current_vibration != (0.0, 0.0);
                self.current_vibration = (0.0, 0.0);
                if self.rate.take().is_some() || vibrating {
                    self.moving = true;
                }
                "OK".to_owned()
            }
            ["STATUS?"] => {
                if let Some(code) = self.faults.motor_fault {
                    format!("STATUS ERROR {code}")
                } else if self.moving {
                    // MOVING is reported once; the move has completed by the next query.
                    self.settle();
                    "STATUS MOVING".to_owned()
                } else {
                    status_at_rest_or_turning(self.rate)
                }
            }
            ["WAIT", ms] if ms.parse::<u64>().is_ok() => {
                if let Some(code) = self.faults.motor_fault {
                    format!("ERR {code} motor fault")
                } else {
                    self.settle();
                    "SETTLED".to_owned()
                }
            }
            ["WAIT", ..] => "ERR 2 WAIT takes a timeout in ms".to_owned(),
            // Echoed escaped (`escape_default`): the reply stays printable ASCII (§3.1)
            // whatever bytes the command had.
            _ => format!(
                "ERR 1 unknown command \"{}\"",
                line.chars().take(40).collect::<String>().escape_default()
            ),
        }
    }
}

/// `STATUS?` once settled: `STATUS TURNING <axis> <deg_per_s>` (the commanded rate, as
/// `RATE` takes it) or `STATUS SETTLED` at rest.
fn status_at_rest_or_turning(rate: Option<RateCommand>) -> String {
    match rate {
        Some(r) => format!(
            "STATUS TURNING {} {:.6}",
            r.axis.name(),
            r.rate_rad_s.to_degrees()
        ),
        None => "STATUS SETTLED".to_owned(),
    }
}

/// Runs `positioner` on `stream` until the host closes it: one reply line (CR LF) per
/// command line; lines over 256 bytes are answered `ERR 2 line too long`.
pub async fn serve_lines<S>(positioner: Arc<Mutex<SimPositioner>>, stream: S) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Send,
{
    let (reader, mut writer) = tokio::io::split(stream);
    let mut reader = BufReader::new(reader);
    while let Some(line) = next_line(&mut reader).await? {
        let reply = match line {
            CommandLine::TooLong => vec!["ERR 2 line too long".to_owned()],
            CommandLine::Text(line) => lock(&positioner).handle_line(&line),
        };
        for line in reply {
            writer.write_all(format!("{line}\r\n").as_bytes()).await?;
        }
        writer.flush().await?;
    }
    Ok(())
}

fn lock(positioner: &Mutex<SimPositioner>) -> MutexGuard<'_, SimPositioner> {
    positioner.lock().unwrap_or_else(|e| e.into_inner())
}

/// A simulated positioner served on a pseudo-terminal until dropped.
pub struct PtyPositionerServer {
    path: String,
    positioner: Arc<Mutex<SimPositioner>>,
    task: JoinHandle<std::io::Result<()>>,
    // Held open so the pty stays up between host connections.
    _slave: TTYPort,
}

impl PtyPositionerServer {
    /// Creates a pty pair and serves `positioner` on it. Must be called inside a tokio
    /// runtime.
    pub fn start(positioner: SimPositioner) -> Result<Self> {
        let PtyEnd {
            stream,
            path,
            slave,
        } = open_pty("positioner pty", LineFull::Wait)?;
        let positioner = Arc::new(Mutex::new(positioner));
        let task = tokio::spawn(serve_lines(Arc::clone(&positioner), stream));
        Ok(Self {
            path,
            positioner,
            task,
            _slave: slave,
        })
    }

    /// The path a host opens (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Looks at the positioner's state (commands received, orientation, rate).
    pub fn with_positioner<T>(&self, f: impl FnOnce(&SimPositioner) -> T) -> T {
        f(&lock(&self.positioner))
    }
}

impl Drop for PtyPositionerServer {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncBufReadExt;

    #[test]
    fn commands_and_replies() {
        let mut p = SimPositioner::new();
        let mut say = |line: &str| p.handle_line(line).join("\n");
        assert_eq!(say("POS 0 90 0"), "OK");
        assert_eq!(say("STATUS?"), "STATUS MOVING");
        assert_eq!(say("STATUS?"), "STATUS SETTLED");
        assert_eq!(say("RATE Z 10"), "OK");
        assert_eq!(say("WAIT 1000"), "SETTLED");
        assert_eq!(say("STATUS?"), "STATUS TURNING Z 10.000000");
        assert!(say("RATE Z 1000").starts_with("ERR 4 "));
        assert!(say("RATE W 1").starts_with("ERR 2 "));
        assert!(say("POS 1 2").starts_with("ERR 2 "));
        assert!(say("POS nan 0 0").starts_with("ERR 2 "));
        assert!(say("RATE Z").starts_with("ERR 2 "));
        assert!(say("JUMP").starts_with("ERR 1 "));
        assert_eq!(say("STOP"), "OK");
        assert!(p.rate().is_none());
        assert_eq!(p.log().len(), 13);
    }

    /// Found by the `positioner_device` fuzz target: an unknown command with non-ASCII
    /// bytes was echoed back verbatim, a reply the host refuses as not printable ASCII.
    #[test]
    fn unknown_commands_are_echoed_in_printable_ascii() {
        let mut p = SimPositioner::new();
        for line in ["WA\u{FFFD}\u{FFFD} 1 2", "é\tx\u{1b}", "\"quoted\" \\"] {
            let reply = p.handle_line(line).join("\n");
            assert!(reply.starts_with("ERR 1 unknown command \""), "{reply:?}");
            assert!(
                reply.bytes().all(|b| (0x20..0x7F).contains(&b)),
                "{line:?} is answered {reply:?}"
            );
        }
    }

    #[test]
    fn chosen_moves_settle_vibrating_until_the_next_command() {
        let site = MotionSite {
            latitude_deg: 55.0,
            local_g_mps2: 9.81,
        };
        let handle = MotionHandle::new(MotionState::resting(
            &Orientation::z_up_x_north().c_block_from_ned(),
            &site,
        ));
        let mut p = SimPositioner::new()
            .drive(handle.clone(), site)
            .with_vibration_on_moves(vec![1], 0.3, 0.02);
        let vib = || {
            let s = handle.get();
            (s.vibration_rms_mps2, s.vibration_rms_rad_s)
        };
        let mut say = |line: &str| p.handle_line(line).join("\n");
        assert_eq!(say("POS 0 90 0"), "OK");
        assert_eq!(say("WAIT 1000"), "SETTLED");
        assert_eq!(vib(), (0.0, 0.0));
        assert!(
            say("POS 1 2").starts_with("ERR 2 "),
            "a refused POS is not a move"
        );
        assert_eq!(say("POS 0 -90 0"), "OK");
        assert_eq!(say("WAIT 1000"), "SETTLED");
        assert_eq!(vib(), (0.3, 0.02));
        assert_eq!(say("STOP"), "OK");
        assert_eq!(say("WAIT 1000"), "SETTLED");
        assert_eq!(vib(), (0.0, 0.0));
        assert_eq!(say("POS 0 0 0"), "OK");
        assert_eq!(say("WAIT 1000"), "SETTLED");
        assert_eq!(vib(), (0.0, 0.0));
        assert_eq!(p.moves_made(), 3);
    }

    #[tokio::test]
    async fn over_long_lines_are_refused_and_skipped() {
        let (mut host, device) = tokio::io::duplex(4096);
        tokio::spawn(serve_lines(
            Arc::new(Mutex::new(SimPositioner::new())),
            device,
        ));
        let mut line = "X".repeat(600);
        line.push_str("\r\nID?\r\n");
        host.write_all(line.as_bytes()).await.unwrap();
        let mut reader = BufReader::new(host);
        let mut reply = String::new();
        reader.read_line(&mut reply).await.unwrap();
        assert_eq!(reply, "ERR 2 line too long\r\n");
        reply.clear();
        reader.read_line(&mut reply).await.unwrap();
        assert_eq!(reply, "ID strapcal-sim-positioner 1.0\r\n");
    }
}
