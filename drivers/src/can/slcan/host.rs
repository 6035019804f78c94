//! [`SlcanBus`]: the host side of slcan over any async byte stream.
//!
//! Opening sends `C` (close, in case the adapter was left open; its answer is ignored), then
//! `Sn` and `O`, each of which must be answered CR within the command timeout. Frames are
//! sent without waiting for the adapter's `z`/`Z`; those and stray CRs are consumed by
//! [`CanBus::recv`], and a BEL in reply to a frame is reported as
//! [`BusError::AdapterRefused`]. Malformed lines are counted and skipped.

use std::collections::VecDeque;
use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{
    AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, DuplexStream, ReadHalf, WriteHalf,
};
use tokio::time::Instant;

use super::codec::{SlcanBitrate, SlcanDecoder, SlcanLine, SlcanParseError};
use crate::can::bus::CanBus;
use crate::can::frame::{BusError, CanEvent, CanFrame};
use crate::transport::serial_bridge;
use crate::{Error, ErrorKind, Result};

/// How long an adapter may take to answer `S`, `O` or `C`.
const COMMAND_TIMEOUT: Duration = Duration::from_millis(1000);

/// A CAN bus reached through an slcan adapter on a byte stream.
pub struct SlcanBus<S> {
    reader: ReadHalf<S>,
    writer: WriteHalf<S>,
    decoder: SlcanDecoder,
    lines: VecDeque<SlcanLine>,
    parsed: Vec<std::result::Result<SlcanLine, SlcanParseError>>,
    read_buf: Vec<u8>,
    write_buf: Vec<u8>,
    name: String,
}

impl<S: AsyncRead + AsyncWrite + Send> SlcanBus<S> {
    /// Sets the adapter on `stream` to `bitrate` and opens its channel; `name` is for messages.
    pub async fn open(stream: S, bitrate: SlcanBitrate, name: impl Into<String>) -> Result<Self> {
        let (reader, writer) = tokio::io::split(stream);
        let mut bus = Self {
            reader,
            writer,
            decoder: SlcanDecoder::new(),
            lines: VecDeque::new(),
            parsed: Vec::new(),
            read_buf: vec![0; 4096],
            write_buf: Vec::with_capacity(64),
            name: name.into(),
        };
        bus.command(SlcanLine::Close).await?;
        let _ = bus.answer("C (close)").await;
        bus.command(SlcanLine::SetBitrate(bitrate)).await?;
        bus.expect_ack(&format!(
            "S{} ({} bit/s)",
            bitrate.code(),
            bitrate.bits_per_s()
        ))
        .await?;
        bus.command(SlcanLine::Open).await?;
        bus.expect_ack("O (open)").await?;
        Ok(bus)
    }

    /// Lines from the adapter that did not parse, so far.
    pub fn malformed_lines(&self) -> u64 {
        self.decoder.malformed()
    }

    /// Closes the adapter's channel (`C`).
    pub async fn close(&mut self) -> Result<()> {
        self.command(SlcanLine::Close).await?;
        self.expect_ack("C (close)").await
    }

    async fn command(&mut self, line: SlcanLine) -> Result<()> {
        self.write_buf.clear();
        line.encode(&mut self.write_buf);
        let io = |e: std::io::Error| {
            Error::new(
                ErrorKind::Disconnected,
                format!("writing {line} to slcan adapter {}: {e}", self.name),
            )
        };
        self.writer.write_all(&self.write_buf).await.map_err(io)?;
        self.writer.flush().await.map_err(io)
    }

    /// Reads once, waiting until `deadline`; `Ok(false)` on timeout.
    async fn fill(&mut self, deadline: Instant) -> Result<bool> {
        let n = match tokio::time::timeout_at(deadline, self.reader.read(&mut self.read_buf)).await
        {
            Err(_) => return Ok(false),
            Ok(Ok(0)) => {
                return Err(Error::new(
                    ErrorKind::Disconnected,
                    format!("slcan adapter {} closed the link", self.name),
                ));
            }
            Ok(Ok(n)) => n,
            Ok(Err(e)) => {
                return Err(Error::new(
                    ErrorKind::Disconnected,
                    format!("reading from slcan adapter {}: {e}", self.name),
                ));
            }
        };
        self.decoder.push(&self.read_buf[..n], &mut self.parsed);
        for parsed in self.parsed.drain(..) {
            match parsed {
                Ok(line) => self.lines.push_back(line),
                Err(e) => tracing::warn!(adapter = %self.name, error = %e, "skipping slcan line"),
            }
        }
        Ok(true)
    }

    /// The adapter's CR or BEL to a command, skipping frames that arrive meanwhile.
    async fn answer(&mut self, what: &str) -> Result<SlcanLine> {
        let deadline = Instant::now() + COMMAND_TIMEOUT;
        loop {
            while let Some(line) = self.lines.pop_front() {
                if matches!(line, SlcanLine::Ack | SlcanLine::Refused) {
                    return Ok(line);
                }
            }
            if !self.fill(deadline).await? {
                return Err(Error::new(
                    ErrorKind::Timeout,
                    format!(
                        "slcan adapter {} did not answer {what} within {} ms",
                        self.name,
                        COMMAND_TIMEOUT.as_millis()
                    ),
                ));
            }
        }
    }

    async fn expect_ack(&mut self, what: &str) -> Result<()> {
        match self.answer(what).await? {
            SlcanLine::Ack => Ok(()),
            _ => Err(Error::new(
                ErrorKind::Nack,
                format!("slcan adapter {} refused {what} (BEL)", self.name),
            )),
        }
    }
}

#[async_trait]
impl<S: AsyncRead + AsyncWrite + Send> CanBus for SlcanBus<S> {
    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        self.command(SlcanLine::Frame(*frame)).await
    }

    async fn recv(&mut self, timeout: Duration) -> Result<Option<CanEvent>> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(line) = self.lines.pop_front() {
                match line {
                    SlcanLine::Frame(frame) => return Ok(Some(CanEvent::Frame(frame))),
                    SlcanLine::Refused => {
                        return Ok(Some(CanEvent::Error(BusError::AdapterRefused)));
                    }
                    // Acknowledgements of our own frames; commands do not come from adapters.
                    _ => {}
                }
            }
            if !self.fill(deadline).await? {
                return Ok(None);
            }
        }
    }

    fn describe(&self) -> String {
        format!("slcan:{}", self.name)
    }
}

/// Opens the slcan adapter on the serial port `path` (115200 baud 8N1; USB adapters and ptys
/// ignore the rate) at `bitrate`. Must be called inside a tokio runtime.
pub async fn open_slcan(path: &str, bitrate: SlcanBitrate) -> Result<SlcanBus<DuplexStream>> {
    let port = serialport::new(path, 115_200)
        .timeout(Duration::from_millis(20))
        .open()
        .map_err(|e| Error::new(ErrorKind::Io, format!("opening slcan adapter {path}: {e}")))?;
    let stream = serial_bridge(port, path)?;
    SlcanBus::open(stream, bitrate, path).await
}
