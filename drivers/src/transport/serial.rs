//! Serial ports through the `serialport` crate, bridged to an async byte stream.
//!
//! `serialport` is blocking; [`serial_bridge`] runs one reader and one writer thread per
//! port and hands the async side a `tokio::io::DuplexStream`. The reader thread polls with
//! a short timeout; when the port fails (board unplugged, pty closed) the duplex ends and
//! the board sees end-of-stream, i.e. [`crate::ErrorKind::Disconnected`].
//!
//! Line settings default to protocol v1's 921600 baud, 8 data bits, no parity, 1 stop bit,
//! no flow control.
//!
//! A full line (the other end not reading: a host gone, or stalled) is not an error. What the
//! writer thread does then is the bridge's [`LineFull`] policy: [`LineFull::Wait`] (hosts,
//! and the simulated block with simulated pacing, whose clock is the host's reading) keeps
//! trying; [`LineFull::DropFrames`] (the simulated block streaming in real time, like a UART
//! without flow control) drops whole frames while the line cannot take them (after a short
//! grace for a reader that is only slow), never a part of one, and logs it.

use std::io::{ErrorKind as IoKind, Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serialport::SerialPort;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

use super::{LinkSettings, StreamBoard};
use crate::{Error, ErrorKind, Result};

/// Line settings of a serial port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialSettings {
    /// Baud rate (protocol v1 default: 921600).
    pub baud: u32,
}

impl Default for SerialSettings {
    fn default() -> Self {
        Self { baud: 921_600 }
    }
}

const POLL: Duration = Duration::from_millis(20);

/// The serial ports present on this machine (paths, sorted), as the operating system lists
/// them; empty when it cannot list them (the error is logged, not fatal: a port can still be
/// named by hand).
pub fn serial_ports() -> Vec<String> {
    match serialport::available_ports() {
        Ok(ports) => {
            let mut paths: Vec<String> = ports.into_iter().map(|p| p.port_name).collect();
            paths.sort();
            paths
        }
        Err(e) => {
            tracing::debug!("listing serial ports: {e}");
            Vec::new()
        }
    }
}

/// Opens the serial port at `path` (8N1, no flow control) as a protocol v1 board.
///
/// Must be called inside a tokio runtime.
pub fn open_serial(
    path: &str,
    serial: &SerialSettings,
    link: LinkSettings,
) -> Result<StreamBoard<DuplexStream>> {
    let port = serialport::new(path, serial.baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(POLL)
        .open()
        .map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!("opening serial port {path} at {} baud: {e}", serial.baud),
            )
        })?;
    // Stale bytes from the board (a stream the last host left running) are dropped. Only the
    // input: flushing our output side discards what a previous host had already sent and the
    // board had not yet taken off the line (on a pty, TCOFLUSH empties the master's input),
    // which loses a request the board must still carry out, e.g. a WRITE_COEFFICIENTS.
    let _ = port.clear(serialport::ClearBuffer::Input);
    let stream = serial_bridge(port, path)?;
    Ok(StreamBoard::new(stream, format!("serial:{path}"), link))
}

/// What the bridge's writer thread does while the line cannot take more bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineFull {
    /// Keep trying until the other end reads (no byte is lost).
    Wait,
    /// Drop whole frames, each ending in `delimiter` (0x00 for protocol v1, CR for slcan),
    /// while the line is full, as a UART without flow control loses them; logs how many. The
    /// port must be non-blocking (a blocking write would wait for room instead).
    DropFrames {
        /// The byte that ends a frame.
        delimiter: u8,
    },
}

/// How often a bridge dropping frames reports how many so far.
const DROP_REPORT_EVERY: Duration = Duration::from_secs(10);

/// Bridges a blocking serial port to an async byte stream (see the module docs); a full line
/// waits ([`LineFull::Wait`]).
///
/// Must be called inside a tokio runtime.
pub fn serial_bridge(port: Box<dyn SerialPort>, name: &str) -> Result<DuplexStream> {
    serial_bridge_with(port, name, LineFull::Wait)
}

/// [`serial_bridge`] with the full-line policy `on_full`.
///
/// Must be called inside a tokio runtime.
pub fn serial_bridge_with(
    port: Box<dyn SerialPort>,
    name: &str,
    on_full: LineFull,
) -> Result<DuplexStream> {
    let handle = tokio::runtime::Handle::try_current().map_err(|e| {
        Error::new(
            ErrorKind::Io,
            format!("serial bridge for {name} needs a tokio runtime: {e}"),
        )
    })?;
    let mut reader_port = port
        .try_clone()
        .map_err(|e| Error::new(ErrorKind::Io, format!("cloning serial port {name}: {e}")))?;
    let mut writer_port = port;
    let _ = reader_port.set_timeout(POLL);
    let _ = writer_port.set_timeout(POLL);
    let (near, far) = tokio::io::duplex(64 * 1024);
    let (mut far_read, mut far_write) = tokio::io::split(far);
    let closed = Arc::new(AtomicBool::new(false));

    let reader_closed = Arc::clone(&closed);
    let reader_handle = handle.clone();
    let reader_name = name.to_owned();
    std::thread::Builder::new()
        .name(format!("serial-rx {name}"))
        .spawn(move || {
            let mut buf = vec![0u8; 4096];
            while !reader_closed.load(Ordering::Relaxed) {
                match reader_port.read(&mut buf) {
                    // serialport reports a quiet line as TimedOut; 0 bytes is end of file
                    // (the other end of a pty closed, the device is gone).
                    Ok(0) => {
                        tracing::debug!(port = %reader_name, "serial port reached end of file; closing link");
                        break;
                    }
                    Ok(n) => {
                        if reader_handle.block_on(far_write.write_all(&buf[..n])).is_err() {
                            break;
                        }
                    }
                    Err(e) if matches!(e.kind(), IoKind::TimedOut | IoKind::WouldBlock | IoKind::Interrupted) => {}
                    Err(e) => {
                        tracing::debug!(port = %reader_name, error = %e, "serial port read failed; closing link");
                        break;
                    }
                }
            }
            reader_closed.store(true, Ordering::Relaxed);
            // End of stream for the async side. Dropping far_write is not enough: the duplex
            // stays open while the writer thread holds its other half.
            let _ = reader_handle.block_on(far_write.shutdown());
        })
        .map_err(|e| Error::new(ErrorKind::Io, format!("starting reader thread for {name}: {e}")))?;

    let writer_name = name.to_owned();
    std::thread::Builder::new()
        .name(format!("serial-tx {name}"))
        .spawn(move || {
            let mut line = LineWriter::new(writer_port, writer_name, on_full);
            let mut buf = vec![0u8; 4096];
            loop {
                match handle.block_on(far_read.read(&mut buf)) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if let Err(e) = line.send(&buf[..n], &closed) {
                            tracing::debug!(port = %line.name, error = %e, "serial port write failed; closing link");
                            break;
                        }
                    }
                }
            }
            closed.store(true, Ordering::Relaxed);
        })
        .map_err(|e| Error::new(ErrorKind::Io, format!("starting writer thread for {name}: {e}")))?;
    Ok(near)
}

/// Whether a write failed only because the line has no room (yet).
fn is_full(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        IoKind::TimedOut | IoKind::WouldBlock | IoKind::Interrupted
    )
}

/// The writer thread's side of the port, with its [`LineFull`] policy.
struct LineWriter {
    port: Box<dyn SerialPort>,
    name: String,
    on_full: LineFull,
    /// Bytes of a frame not yet complete (drop mode: frames go out whole or not at all).
    pending: Vec<u8>,
    /// The rest of a frame that went out in part before the line filled: it goes out first
    /// when the line has room again, so the receiver never sees a cut frame (an slcan peer
    /// would read a cut line as a malformed frame) and frames are only ever dropped whole.
    cut_rest: Vec<u8>,
    dropping: Option<Dropping>,
}

/// How long a dropping bridge waits for room before it drops a frame, while it is not yet
/// dropping: a host that is only slow (a loaded machine) loses nothing; one that is gone
/// costs this once, then frames are dropped at once until it reads again.
const FULL_GRACE: Duration = Duration::from_millis(250);

/// Frames dropped since the line filled.
struct Dropping {
    frames: u64,
    since: Instant,
    reported: Instant,
}

impl LineWriter {
    fn new(port: Box<dyn SerialPort>, name: String, on_full: LineFull) -> Self {
        Self {
            port,
            name,
            on_full,
            pending: Vec::new(),
            cut_rest: Vec::new(),
            dropping: None,
        }
    }

    /// Sends `bytes` under the policy; an error only for a failed port (not a full line).
    fn send(&mut self, bytes: &[u8], closed: &AtomicBool) -> std::io::Result<()> {
        let LineFull::DropFrames { delimiter } = self.on_full else {
            return self.send_waiting(bytes, closed);
        };
        self.pending.extend_from_slice(bytes);
        let Some(end) = self.pending.iter().rposition(|&b| b == delimiter) else {
            return Ok(());
        };
        let mut frames = std::mem::take(&mut self.pending);
        self.pending = frames.split_off(end + 1);
        // The rest of a cut frame first; while it cannot go, every frame here is dropped.
        if !self.cut_rest.is_empty() {
            let rest = std::mem::take(&mut self.cut_rest);
            let sent = self.write_some(&rest)?;
            self.cut_rest = rest[sent..].to_vec();
        }
        let lost = if self.cut_rest.is_empty() {
            let sent = self.write_some(&frames)?;
            if sent == frames.len() {
                if let Some(d) = self.dropping.take() {
                    tracing::info!(port = %self.name, dropped_frames = d.frames, full_for_s = d.since.elapsed().as_secs_f64(), "line free again (a host is reading)");
                }
                return Ok(());
            }
            // A frame cut by the full line is finished later; the frames after it are lost.
            let rest_end = if sent > 0 && frames[sent - 1] != delimiter {
                let end = sent
                    + frames[sent..]
                        .iter()
                        .position(|&b| b == delimiter)
                        .unwrap_or(0);
                self.cut_rest = frames[sent..=end].to_vec();
                end + 1
            } else {
                sent
            };
            frames[rest_end..]
                .iter()
                .filter(|&&b| b == delimiter)
                .count() as u64
        } else {
            frames.iter().filter(|&&b| b == delimiter).count() as u64
        };
        let now = Instant::now();
        match &mut self.dropping {
            None => {
                tracing::warn!(port = %self.name, dropped_frames = lost, "host gone / line full: dropping frames while nobody reads, as a UART without flow control does");
                self.dropping = Some(Dropping {
                    frames: lost,
                    since: now,
                    reported: now,
                });
            }
            Some(d) => {
                d.frames += lost;
                if now.duration_since(d.reported) >= DROP_REPORT_EVERY {
                    d.reported = now;
                    tracing::warn!(port = %self.name, dropped_frames = d.frames, full_for_s = d.since.elapsed().as_secs_f64(), "host gone / line full: still dropping frames");
                }
            }
        }
        Ok(())
    }

    /// Writes what the line takes; how many bytes. A full line is retried for
    /// [`FULL_GRACE`] while the bridge is not dropping frames yet (a slow reader is not a gone
    /// one), and given up at once while it is.
    fn write_some(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        let mut sent = 0;
        let started = Instant::now();
        while sent < bytes.len() {
            match self.port.write(&bytes[sent..]) {
                Ok(0) => break,
                Ok(n) => sent += n,
                Err(e) if is_full(&e) => {
                    if self.dropping.is_some() || started.elapsed() >= FULL_GRACE {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(e) => return Err(e),
            }
        }
        Ok(sent)
    }

    /// Writes all of `bytes`, waiting while the line is full, until the bridge closes.
    fn send_waiting(&mut self, bytes: &[u8], closed: &AtomicBool) -> std::io::Result<()> {
        let mut sent = 0;
        while sent < bytes.len() && !closed.load(Ordering::Relaxed) {
            sent += self.write_some(&bytes[sent..])?;
        }
        match self.port.flush() {
            Err(e) if !is_full(&e) => Err(e),
            _ => Ok(()),
        }
    }
}
