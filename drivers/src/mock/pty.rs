//! The simulated block on a pseudo-terminal, so hosts reach it through the real serial path.
//!
//! The firmware runs on the pty's master side; the slave side's path (`/dev/pts/N`) is what
//! a host opens with `serialport`, exactly as it would open `/dev/ttyUSB0`. A pty accepts any
//! baud rate and runs at memory speed.

use serialport::{SerialPort, TTYPort};
use tokio::task::JoinHandle;

use super::device::SimDevice;
use super::firmware::{Pacing, serve};
use crate::transport::serial_bridge;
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

/// Creates a pty pair and bridges its master; `what` names the bridge in logs.
pub(crate) fn open_pty(what: &str) -> Result<PtyEnd> {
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
    let stream = serial_bridge(Box::new(master), &format!("{what} {path}"))?;
    Ok(PtyEnd {
        stream,
        path,
        slave,
    })
}

impl PtyBoardServer {
    /// Creates a pty pair and serves `device` on it. Must be called inside a tokio runtime.
    pub fn start(device: SimDevice, pacing: Pacing) -> Result<Self> {
        let PtyEnd {
            stream,
            path,
            slave,
        } = open_pty("pty master")?;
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
