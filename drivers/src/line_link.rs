//! A line-based ASCII link to an instrument — the serial positioner (`docs/rig.md`) and the
//! serial chamber (`docs/chamber.md`) speak the same way: a command line out, one reply
//! line back within a timeout, `ERR <code> <text>` for a refusal, and after a timeout or a
//! garbled reply `ID?` to skip whatever late answer is still on its way.
//!
//! Messages name the instrument by its label (`positioner on serial:/dev/ttyUSB1`,
//! `serial chamber on /dev/ttyUSB2`) and the command.

use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt, BufReader, ReadHalf, WriteHalf};

use crate::rig::serial::{ReplyError, read_reply, shown};
use crate::{Error, ErrorKind, Result};

/// One instrument's line link.
#[derive(Debug)]
pub(crate) struct LineLink<S> {
    reader: BufReader<ReadHalf<S>>,
    writer: WriteHalf<S>,
    /// Names the instrument in messages.
    pub(crate) label: String,
    /// The protocol's document, named in protocol errors (`docs/rig.md`).
    doc: &'static str,
    /// The line's baud rate, named in a timeout's hint.
    baud: u32,
    // Set after a timeout or an unexpected reply: a late answer may still arrive.
    desynced: bool,
}

/// An `ERR <code> <text>` reply, split.
pub(crate) struct Refusal<'a> {
    /// The code, if the reply has a numeric one.
    pub(crate) code: Option<u16>,
    /// The text after it.
    pub(crate) text: &'a str,
}

impl<'a> Refusal<'a> {
    /// `reply` as a refusal, if it is one.
    pub(crate) fn parse(reply: &'a str) -> Option<Self> {
        if reply != "ERR" && !reply.starts_with("ERR ") {
            return None;
        }
        let mut words = reply.splitn(3, ' ').skip(1);
        let code = words.next().and_then(|c| c.parse::<u16>().ok());
        Some(Self {
            code,
            text: words.next().unwrap_or("").trim(),
        })
    }
}

impl<S> LineLink<S>
where
    S: AsyncRead + AsyncWrite + Send,
{
    /// A link on `stream`.
    pub(crate) fn new(stream: S, label: String, doc: &'static str, baud: u32) -> Self {
        let (reader, writer) = tokio::io::split(stream);
        Self {
            reader: BufReader::new(reader),
            writer,
            label,
            doc,
            baud,
            desynced: false,
        }
    }

    /// A protocol error: `command` answered with `reply` where `expected` was due; the next
    /// exchange resynchronises first.
    pub(crate) fn unexpected(&mut self, command: &str, reply: &str, expected: &str) -> Error {
        self.desynced = true;
        Error::new(
            ErrorKind::Protocol,
            format!(
                "{} answered `{command}` with {}; expected `{expected}` or `ERR <code> <text>` \
                 ({})",
                self.label,
                shown(reply.as_bytes()),
                self.doc
            ),
        )
    }

    /// The text of an `ID <text>` reply to `ID?`, or the protocol error naming what came.
    pub(crate) fn identification(&mut self, reply: &str) -> Result<String> {
        match reply.strip_prefix("ID ").map(str::trim) {
            Some(text) if !text.is_empty() => Ok(text.to_owned()),
            _ => Err(self.unexpected("ID?", reply, "ID <text>")),
        }
    }

    async fn send(&mut self, command: &str) -> Result<()> {
        let line = format!("{command}\r\n");
        let sent = async {
            self.writer.write_all(line.as_bytes()).await?;
            self.writer.flush().await
        };
        sent.await.map_err(|e| {
            Error::new(
                ErrorKind::Disconnected,
                format!("{}: sending `{command}`: {e}", self.label),
            )
        })
    }

    /// After a timeout or an unexpected reply a late answer may still be on its way: sends
    /// `ID?` and skips every line up to its `ID` reply, so the next line read answers the
    /// next command.
    async fn resync(&mut self, timeout: Duration) -> Result<()> {
        self.send("ID?").await?;
        let skip = async {
            let mut partial = Vec::new();
            loop {
                match read_reply(&mut self.reader, &mut partial).await {
                    Ok(line) if line.starts_with("ID ") => return Ok(()),
                    Ok(_) | Err(ReplyError::Garbled(..)) => {}
                    Err(e) => return Err(e),
                }
            }
        };
        match tokio::time::timeout(timeout, skip).await {
            Ok(Ok(())) => {
                self.desynced = false;
                Ok(())
            }
            Err(_) => Err(Error::new(
                ErrorKind::Timeout,
                format!(
                    "{} did not answer `ID?` (resynchronising after an earlier failure) \
                     within {} ms",
                    self.label,
                    timeout.as_millis()
                ),
            )),
            Ok(Err(_)) => Err(Error::new(
                ErrorKind::Disconnected,
                format!("{} closed the link while resynchronising", self.label),
            )),
        }
    }

    /// Sends `command` and returns the first non-empty reply line within `timeout` — an
    /// `ERR` reply included ([`Refusal::parse`]: what it means is the instrument's).
    pub(crate) async fn exchange(&mut self, command: &str, timeout: Duration) -> Result<String> {
        if self.desynced {
            self.resync(timeout).await?;
        }
        self.send(command).await?;
        let mut partial = Vec::new();
        let reply = tokio::time::timeout(timeout, read_reply(&mut self.reader, &mut partial)).await;
        match reply {
            Err(_) => {
                self.desynced = true;
                let received = if partial.is_empty() {
                    "nothing received".to_owned()
                } else {
                    format!("received {} without a line end", shown(&partial))
                };
                Err(Error::new(
                    ErrorKind::Timeout,
                    format!(
                        "{} did not answer `{command}` within {} ms ({received}); check that \
                         it is powered, on this port and at {} baud",
                        self.label,
                        timeout.as_millis(),
                        self.baud
                    ),
                ))
            }
            Ok(Err(ReplyError::Io(e))) => Err(Error::new(
                ErrorKind::Disconnected,
                format!("{}: reading the answer to `{command}`: {e}", self.label),
            )),
            Ok(Err(ReplyError::Closed)) => Err(Error::new(
                ErrorKind::Disconnected,
                format!("{} closed the link after `{command}`", self.label),
            )),
            Ok(Err(ReplyError::Garbled(why, bytes))) => {
                self.desynced = true;
                Err(Error::new(
                    ErrorKind::Protocol,
                    format!(
                        "{} answered `{command}` with a reply that {why}: {}",
                        self.label,
                        shown(&bytes)
                    ),
                ))
            }
            Ok(Ok(reply)) => Ok(reply),
        }
    }
}
