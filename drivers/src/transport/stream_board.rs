//! [`StreamBoard`]: the host side of protocol v1 over any async byte stream.
//!
//! Request/answer: the host sends one request and waits for its answer, up to
//! [`LinkSettings::answer_timeout`]; SAMPLES that arrive meanwhile are queued (while
//! streaming) or dropped (after STOP_STREAM). A request without an answer is sent again up
//! to [`LinkSettings::retries`] times; every request of protocol v1 is idempotent.

use std::collections::VecDeque;
use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadHalf, WriteHalf};
use tokio::time::Instant;

use crate::answer::{answers, expect_ack, expect_coefficients, expect_identity, request_name};
use crate::board::{Board, ChannelCoefficients, Identity, InputSource, LinkStats, Sample};
use crate::protocol::{HostDecoder, Request, Response};
use crate::{Error, ErrorKind, Result};

/// Timing of the host side of the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkSettings {
    /// How long to wait for the answer to one request.
    pub answer_timeout: Duration,
    /// How long to wait for the next sample while streaming.
    pub sample_timeout: Duration,
    /// How many times an unanswered request is sent again.
    pub retries: u32,
}

impl Default for LinkSettings {
    fn default() -> Self {
        Self {
            answer_timeout: Duration::from_millis(1000),
            sample_timeout: Duration::from_millis(2000),
            retries: 2,
        }
    }
}

/// A board reached over a byte stream.
pub struct StreamBoard<S> {
    reader: ReadHalf<S>,
    writer: WriteHalf<S>,
    decoder: HostDecoder,
    decoded: Vec<Response>,
    responses: VecDeque<Response>,
    samples: VecDeque<Sample>,
    read_buf: Vec<u8>,
    frame: Vec<u8>,
    settings: LinkSettings,
    name: String,
}

impl<S: AsyncRead + AsyncWrite + Send> StreamBoard<S> {
    /// Speaks protocol v1 over `stream`; `name` says where the board is, for messages.
    pub fn new(stream: S, name: impl Into<String>, settings: LinkSettings) -> Self {
        let (reader, writer) = tokio::io::split(stream);
        Self {
            reader,
            writer,
            decoder: HostDecoder::new(),
            decoded: Vec::new(),
            responses: VecDeque::new(),
            samples: VecDeque::new(),
            read_buf: vec![0; 16 * 1024],
            frame: Vec::with_capacity(64),
            settings,
            name: name.into(),
        }
    }

    async fn send(&mut self, request: &Request) -> Result<()> {
        self.frame.clear();
        self.frame.extend_from_slice(&request.to_frame());
        let name = request_name(request.message_type());
        let io = |e: std::io::Error| {
            Error::new(
                ErrorKind::Disconnected,
                format!("sending {name} to {}: {e}", self.name),
            )
        };
        self.writer.write_all(&self.frame).await.map_err(io)?;
        self.writer.flush().await.map_err(io)
    }

    /// Reads one chunk (waiting until `deadline`) and sorts what it decodes.
    async fn fill(&mut self, deadline: Instant, waiting_for: &str) -> Result<()> {
        let read = tokio::time::timeout_at(deadline, self.reader.read(&mut self.read_buf)).await;
        let n = match read {
            Err(_) => {
                return Err(Error::new(
                    ErrorKind::Timeout,
                    format!("{} did not send {waiting_for} in time", self.name),
                ));
            }
            Ok(Ok(0)) => {
                return Err(Error::new(
                    ErrorKind::Disconnected,
                    format!(
                        "{} closed the link while the station waited for {waiting_for}",
                        self.name
                    ),
                ));
            }
            Ok(Ok(n)) => n,
            Ok(Err(e)) => {
                return Err(Error::new(
                    ErrorKind::Disconnected,
                    format!(
                        "reading from {} while waiting for {waiting_for}: {e}",
                        self.name
                    ),
                ));
            }
        };
        self.decoder.push(&self.read_buf[..n], &mut self.decoded);
        for response in self.decoded.drain(..) {
            match response {
                Response::Samples(sample) => self.samples.push_back(sample),
                other => self.responses.push_back(other),
            }
        }
        Ok(())
    }

    async fn exchange(&mut self, request: &Request) -> Result<Response> {
        self.exchange_attempts(request, self.settings.retries + 1)
            .await
    }

    async fn exchange_attempts(&mut self, request: &Request, attempts: u32) -> Result<Response> {
        let name = request_name(request.message_type());
        for attempt in 0..attempts.max(1) {
            self.send(request).await?;
            let deadline = Instant::now() + self.settings.answer_timeout;
            loop {
                if let Some(pos) = self.responses.iter().position(|r| answers(request, r)) {
                    let response = self.responses.remove(pos).expect("position is in range");
                    self.responses.clear();
                    return Ok(response);
                }
                match self.fill(deadline, &format!("the answer to {name}")).await {
                    Ok(()) => {}
                    Err(e) if e.kind() == ErrorKind::Timeout => {
                        tracing::warn!(board = %self.name, request = name, attempt, "no answer, retrying");
                        break;
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        Err(Error::new(
            ErrorKind::Timeout,
            format!(
                "{} did not answer {name} ({} attempts, {} ms each)",
                self.name,
                attempts.max(1),
                self.settings.answer_timeout.as_millis()
            ),
        ))
    }
}

#[async_trait]
impl<S: AsyncRead + AsyncWrite + Send> Board for StreamBoard<S> {
    async fn identify(&mut self) -> Result<Identity> {
        let request = Request::Identify;
        let response = self.exchange(&request).await?;
        expect_identity(&request, response, &self.name)
    }

    async fn configure(&mut self, sample_rate_hz: u32, channel_mask: u32) -> Result<()> {
        let request = Request::Configure {
            sample_rate_hz,
            channel_mask,
        };
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)
    }

    async fn set_input(&mut self, channel_mask: u32, input: InputSource) -> Result<()> {
        let request = Request::SetInput {
            channel_mask,
            input,
        };
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)
    }

    async fn start_stream(&mut self) -> Result<()> {
        // START_STREAM is not idempotent (a board already streaming answers NACK busy), so a
        // lost ACK is recovered with STOP_STREAM, then START_STREAM again (docs/protocol.md 6.3).
        let request = Request::StartStream;
        let mut attempt = 0;
        loop {
            self.samples.clear();
            self.decoder.expect_stream_start();
            match self.exchange_attempts(&request, 1).await {
                Ok(response) => return expect_ack(&request, response, &self.name),
                Err(e) if e.kind() == ErrorKind::Timeout && attempt < self.settings.retries => {
                    attempt += 1;
                    self.stop_stream().await?;
                }
                Err(e) => return Err(e),
            }
        }
    }

    async fn stop_stream(&mut self) -> Result<()> {
        let request = Request::StopStream;
        let response = self.exchange(&request).await;
        self.samples.clear();
        expect_ack(&request, response?, &self.name)
    }

    async fn read_samples(&mut self, out: &mut Vec<Sample>, max: usize) -> Result<()> {
        let deadline = Instant::now() + self.settings.sample_timeout;
        while self.samples.is_empty() {
            self.fill(deadline, "SAMPLES").await?;
        }
        let n = self.samples.len().min(max.max(1));
        out.extend(self.samples.drain(..n));
        Ok(())
    }

    async fn write_coefficients(&mut self, coefficients: &[ChannelCoefficients]) -> Result<()> {
        let request = Request::WriteCoefficients(coefficients.to_vec());
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)
    }

    async fn read_coefficients(&mut self) -> Result<Vec<ChannelCoefficients>> {
        let request = Request::ReadCoefficients;
        let response = self.exchange(&request).await?;
        expect_coefficients(&request, response, &self.name)
    }

    fn link_stats(&self) -> LinkStats {
        self.decoder.stats()
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
