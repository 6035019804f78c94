//! A simulated slcan (Lawicel) USB-CAN adapter: slcan lines on a byte stream, frames on a
//! [`crate::can::SimBus`].
//!
//! It answers like a Lawicel CANUSB: `Sn` CR while closed (BEL while open), `O`/`C` CR, a
//! frame `z`/`Z` while open (BEL while closed), BEL for anything it cannot parse. Frames from
//! the bus are written as `t`/`T`/`r`/`R` lines while the channel is open. Bus errors have no
//! line in slcan and are not forwarded. [`SlcanPtyAdapter`] serves it on a pseudo-terminal,
//! so a host reaches it through the real serial path as it would `/dev/ttyACM0`.

use std::time::Duration;

use serialport::TTYPort;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::task::JoinHandle;

use super::pty::{PtyEnd, open_pty};
use crate::Result;
use crate::can::bus::{CanBus, SimBusNode};
use crate::can::frame::{CanEvent, CanId};
use crate::can::slcan::{SlcanDecoder, SlcanLine};
use crate::transport::LineFull;

/// Runs the adapter between `stream` (host side) and `node` until the host closes the stream.
pub async fn serve_slcan<S>(stream: S, mut node: SimBusNode) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Send + 'static,
{
    let (mut reader, mut writer) = tokio::io::split(stream);
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(64);
    let reader_task = tokio::spawn(async move {
        let mut buf = vec![0u8; 4096];
        while let Ok(n @ 1..) = reader.read(&mut buf).await {
            if tx.send(buf[..n].to_vec()).await.is_err() {
                break;
            }
        }
    });
    let mut decoder = SlcanDecoder::new();
    let mut lines = Vec::new();
    let mut out = Vec::with_capacity(256);
    let mut open = false;
    let result = loop {
        out.clear();
        tokio::select! {
            bytes = rx.recv() => {
                let Some(bytes) = bytes else { break Ok(()) };
                decoder.push(&bytes, &mut lines);
                for line in lines.drain(..) {
                    let reply = match line {
                        Ok(SlcanLine::SetBitrate(_)) if !open => SlcanLine::Ack,
                        Ok(SlcanLine::Open) => { open = true; SlcanLine::Ack }
                        Ok(SlcanLine::Close) => { open = false; SlcanLine::Ack }
                        Ok(SlcanLine::Frame(frame)) if open => {
                            if node.send(&frame).await.is_err() {
                                SlcanLine::Refused
                            } else {
                                SlcanLine::Queued { extended: matches!(frame.id(), CanId::Extended(_)) }
                            }
                        }
                        _ => SlcanLine::Refused,
                    };
                    reply.encode(&mut out);
                }
            }
            event = node.recv(Duration::from_secs(3600)) => {
                match event {
                    Ok(Some(CanEvent::Frame(frame))) if open => SlcanLine::Frame(frame).encode(&mut out),
                    Ok(_) => {}
                    Err(_) => break Ok(()),
                }
            }
        }
        if !out.is_empty() {
            if let Err(e) = writer.write_all(&out).await {
                break Err(e);
            }
            if let Err(e) = writer.flush().await {
                break Err(e);
            }
        }
    };
    reader_task.abort();
    result
}

/// The simulated adapter on a pseudo-terminal, until dropped.
pub struct SlcanPtyAdapter {
    path: String,
    task: JoinHandle<std::io::Result<()>>,
    // Held open so the pty stays up between host connections.
    _slave: TTYPort,
}

impl SlcanPtyAdapter {
    /// Creates a pty pair and bridges it to `node`. Must be called inside a tokio runtime.
    pub fn start(node: SimBusNode) -> Result<Self> {
        let PtyEnd {
            stream,
            path,
            slave,
        } = open_pty(
            "slcan adapter pty",
            // Like a real adapter, it keeps forwarding the bus while no host reads.
            LineFull::DropFrames { delimiter: b'\r' },
        )?;
        let task = tokio::spawn(serve_slcan(stream, node));
        Ok(Self {
            path,
            task,
            _slave: slave,
        })
    }

    /// The path a host opens (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }
}

impl Drop for SlcanPtyAdapter {
    fn drop(&mut self) {
        self.task.abort();
    }
}
