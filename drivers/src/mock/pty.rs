//! The simulated block on a pseudo-terminal, so hosts reach it through the real serial path.
//!
//! The firmware runs on the pty's master side; the slave side's path (`/dev/pts/N`) is what
//! a host opens with `serialport`, exactly as it would open `/dev/ttyUSB0`. A pty accepts any
//! baud rate and runs at memory speed.
//!
//! The server outlives its hosts. It holds a slave handle of its own, so the master never
//! sees end-of-file when a host closes (or is killed), and the path stays; a host may open it
//! again and is answered. While nobody reads, a block streaming in real time keeps streaming
//! and the bridge drops whole frames the full line cannot take, logging it
//! ([`crate::transport::LineFull::DropFrames`]); with simulated pacing the board's clock is the
//! host's reading, so it waits instead. Why this matters: the bridge used to treat the
//! write timeout of a full line as a failed port and close the link, and the server exited.

use serialport::{SerialPort, TTYPort};
use tokio::task::JoinHandle;

use super::device::SimDevice;
use super::firmware::{Pacing, serve};
use crate::transport::{LineFull, serial_bridge_with};
use crate::{Error, ErrorKind, Result};

/// A simulated block served on a pseudo-terminal until dropped or the host unplugs it.
pub struct PtyBoardServer {
    path: String,
    task: Option<JoinHandle<std::io::Result<()>>>,
    // Held open so the pty stays up between host connections.
    _slave: TTYPort,
}

/// The device side of a fresh pseudo-terminal: the master bridged to an async byte stream,
/// the slave's path (what a host opens), and the slave handle that keeps the pty up between
/// host connections.
pub(crate) struct PtyEnd {
    /// The master side as an async byte stream.
    pub stream: tokio::io::DuplexStream,
    /// The slave's path, `/dev/pts/N`.
    pub path: String,
    /// Held open by the server.
    pub slave: TTYPort,
}

/// Creates a pty pair and bridges its master with the full-line policy `on_full`; `what`
/// names the bridge in logs.
pub(crate) fn open_pty(what: &str, on_full: LineFull) -> Result<PtyEnd> {
    // `pair()` takes no flock on the slave, so the host's exclusive open succeeds while the
    // server keeps its own slave handle open.
    let (master, slave) = TTYPort::pair().map_err(|e| {
        Error::new(
            ErrorKind::Io,
            format!("creating a pseudo-terminal pair: {e}"),
        )
    })?;
    let path = slave
        .name()
        .ok_or_else(|| Error::new(ErrorKind::Io, "the pseudo-terminal has no path"))?;
    if on_full != LineFull::Wait {
        // A blocking write would wait for room; dropping frames needs EAGAIN instead.
        set_nonblocking(&master)
            .map_err(|e| Error::new(ErrorKind::Io, format!("{what} {path}: {e}")))?;
    }
    let stream = serial_bridge_with(Box::new(master), &format!("{what} {path}"), on_full)?;
    Ok(PtyEnd {
        stream,
        path,
        slave,
    })
}

/// Sets O_NONBLOCK on `port`'s file (shared with its clones).
fn set_nonblocking(port: &TTYPort) -> std::result::Result<(), nix::Error> {
    use nix::fcntl::{FcntlArg, OFlag, fcntl};
    use std::os::fd::AsRawFd;
    let fd = port.as_raw_fd();
    let flags = OFlag::from_bits_truncate(fcntl(fd, FcntlArg::F_GETFL)?);
    fcntl(fd, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map(drop)
}

impl PtyBoardServer {
    /// Creates a pty pair and serves `device` on it. Must be called inside a tokio runtime.
    ///
    /// With [`Pacing::RealTime`] a full line (no host reading) drops frames; with
    /// [`Pacing::Simulated`] it holds the board's clock.
    pub fn start(device: SimDevice, pacing: Pacing) -> Result<Self> {
        let on_full = match pacing {
            Pacing::RealTime => LineFull::DropFrames { delimiter: 0x00 },
            Pacing::Simulated => LineFull::Wait,
        };
        let PtyEnd {
            stream,
            path,
            slave,
        } = open_pty("pty master", on_full)?;
        let task = tokio::spawn(serve(device, stream, pacing));
        Ok(Self {
            path,
            task: Some(task),
            _slave: slave,
        })
    }

    /// The path a host opens (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Waits until the firmware stops (host closed the link or an injected unplug).
    pub async fn wait(mut self) -> std::io::Result<()> {
        match self.task.take() {
            Some(task) => task.await.unwrap_or_else(|e| Err(std::io::Error::other(e))),
            None => Ok(()),
        }
    }
}

impl Drop for PtyBoardServer {
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            task.abort();
        }
    }
}
