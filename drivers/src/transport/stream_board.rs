//! [`StreamBoard`]: the host side of protocol v1 and v2 over any async byte stream.
//!
//! Request/answer: the host sends one request and waits for its answer, up to
//! [`LinkSettings::answer_timeout`]; SAMPLES that arrive meanwhile are queued (while
//! streaming) or dropped (after STOP_STREAM). A request without an answer is sent again up
//! to [`LinkSettings::retries`] times; every request of protocol v1 is idempotent.
//!
//! Connecting (`docs/protocol.md` §2, §6.3, §6.4): the first request after opening is
//! preceded by one 0x00 (it ends any partial frame in the board's receiver) and gets at least
//! [`WRITE_ANSWER_TIMEOUT`] for its answer, since the board may still be finishing a
//! WRITE_COEFFICIENTS a previous host sent before it vanished. An IDENTITY of a protocol
//! version other than 1 is refused, and an answer that passes CRC but does not decode is
//! reported at once as malformed (naming the field), not retried as if it were lost.

use std::collections::VecDeque;
use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadHalf, WriteHalf};
use tokio::time::Instant;

use crate::answer::{
    answers, expect_ack, expect_coefficients, expect_identity, expect_model_data,
    expect_model_status, request_name, response_type_name,
};
use crate::board::{
    Board, ChannelCoefficients, CompensatedSample, Identity, InputSource, LinkStats, ModelStatus,
    OutputMode, Sample,
};
use crate::protocol::{HostDecoder, MessageError, Request, Response, msg};
use crate::{Error, ErrorKind, Result};

/// The shortest wait for the answer to WRITE_COEFFICIENTS, and to the first request after
/// opening (the board may be finishing an NVM write): `docs/protocol.md` §6.3 gives the board
/// 500 ms for it and asks hosts to wait at least 1 s.
pub const WRITE_ANSWER_TIMEOUT: Duration = Duration::from_millis(1000);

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
    compensated: VecDeque<CompensatedSample>,
    /// The protocol version of the last IDENTITY (v2 requests are refused locally to a v1
    /// board).
    version: Option<u8>,
    read_buf: Vec<u8>,
    frame: Vec<u8>,
    settings: LinkSettings,
    name: String,
    /// Whether a request went out since opening (the leading 0x00 and the longer first wait).
    spoke: bool,
    /// Malformed payloads (other than SAMPLES) received during the current exchange.
    malformed: Vec<MessageError>,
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
            compensated: VecDeque::new(),
            version: None,
            read_buf: vec![0; 16 * 1024],
            frame: Vec::with_capacity(64),
            settings,
            name: name.into(),
            spoke: false,
            malformed: Vec::new(),
        }
    }

    async fn send(&mut self, request: &Request) -> Result<()> {
        self.frame.clear();
        if !self.spoke {
            // docs/protocol.md §2: ends any partial frame in the board's receiver.
            self.frame.push(0x00);
            self.spoke = true;
        }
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
        self.malformed.extend(
            self.decoder
                .take_errors()
                .into_iter()
                .filter(|e| e.message_type != msg::SAMPLES && e.message_type != msg::COMPENSATED),
        );
        for response in self.decoded.drain(..) {
            match response {
                Response::Samples(sample) => self.samples.push_back(sample),
                Response::Compensated(sample) => self.compensated.push_back(sample),
                other => self.responses.push_back(other),
            }
        }
        Ok(())
    }

    async fn exchange(&mut self, request: &Request) -> Result<Response> {
        self.exchange_attempts(request, self.settings.retries + 1)
            .await
    }

    /// How long to wait for the answer to `request`.
    fn answer_timeout(&self, request: &Request) -> Duration {
        let first = !self.spoke;
        let nvm = matches!(
            request.message_type(),
            msg::WRITE_COEFFICIENTS | msg::WRITE_MODEL | msg::ACTIVATE_MODEL
        );
        if first || nvm {
            self.settings.answer_timeout.max(WRITE_ANSWER_TIMEOUT)
        } else {
            self.settings.answer_timeout
        }
    }

    /// A malformed answer to `request` received during this exchange, as the error to report.
    fn malformed_answer(&mut self, request: &Request) -> Option<Error> {
        let kind = request.message_type();
        let e = self.malformed.iter().find(|e| match e.message_type {
            msg::ACK | msg::NACK => true,
            msg::IDENTITY => kind == msg::IDENTIFY,
            msg::COEFFICIENTS => kind == msg::READ_COEFFICIENTS,
            msg::MODEL_SLOTS => kind == msg::MODEL_STATUS,
            msg::MODEL_DATA => kind == msg::READ_MODEL,
            _ => false,
        })?;
        Some(Error::new(
            ErrorKind::Protocol,
            format!(
                "{} sent a malformed {} in answer to {}: {}",
                self.name,
                response_type_name(e.message_type),
                request_name(kind),
                e.reason
            ),
        ))
    }

    async fn exchange_attempts(&mut self, request: &Request, attempts: u32) -> Result<Response> {
        let name = request_name(request.message_type());
        let attempts = attempts.max(1);
        self.malformed.clear();
        for attempt in 1..=attempts {
            let timeout = self.answer_timeout(request);
            self.send(request).await?;
            let deadline = Instant::now() + timeout;
            loop {
                if let Some(pos) = self.responses.iter().position(|r| answers(request, r)) {
                    let response = self.responses.remove(pos).expect("position is in range");
                    self.responses.clear();
                    return Ok(response);
                }
                if let Some(e) = self.malformed_answer(request) {
                    return Err(e);
                }
                match self.fill(deadline, &format!("the answer to {name}")).await {
                    Ok(()) => {}
                    Err(e) if e.kind() == ErrorKind::Timeout => {
                        let timeout_ms = timeout.as_millis();
                        if attempt < attempts {
                            tracing::warn!(board = %self.name, request = name, attempt, attempts, timeout_ms, "no answer, retrying");
                        } else {
                            tracing::warn!(board = %self.name, request = name, attempt, attempts, timeout_ms, "no answer to the last attempt, giving up");
                        }
                        break;
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        Err(Error::new(
            ErrorKind::Timeout,
            format!(
                "{} did not answer {name} ({attempts} attempts, {} ms each)",
                self.name,
                self.answer_timeout(request).as_millis()
            ),
        ))
    }
}

impl<S: AsyncRead + AsyncWrite + Send> StreamBoard<S> {
    /// Refuses a v2 request to a board whose IDENTITY said version 1, before sending it.
    fn require_v2(&self, request: &Request) -> Result<()> {
        if self.version == Some(1) {
            return Err(Error::new(
                ErrorKind::Protocol,
                format!(
                    "{} speaks protocol version 1 (channel coefficients only): it has no {}",
                    self.name,
                    request_name(request.message_type())
                ),
            ));
        }
        Ok(())
    }

    /// STOP_STREAM; the samples queued until its ACK are discarded and counted.
    async fn stop_and_discard(&mut self) -> Result<usize> {
        let request = Request::StopStream;
        let response = self.exchange(&request).await;
        let discarded = self.samples.len() + self.compensated.len();
        self.samples.clear();
        self.compensated.clear();
        expect_ack(&request, response?, &self.name)?;
        Ok(discarded)
    }
}

#[async_trait]
impl<S: AsyncRead + AsyncWrite + Send> Board for StreamBoard<S> {
    async fn identify(&mut self) -> Result<Identity> {
        let request = Request::Identify;
        let response = self.exchange(&request).await?;
        let identity = expect_identity(&request, response, &self.name)?;
        self.decoder.expect_adc_bits(identity.adc_bits);
        self.version = Some(identity.protocol_version);
        Ok(identity)
    }

    async fn configure(&mut self, sample_rate_hz: u32, channel_mask: u32) -> Result<()> {
        let request = Request::Configure {
            sample_rate_hz,
            channel_mask,
        };
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)?;
        self.decoder
            .expect_sample_width(channel_mask.count_ones() as usize);
        Ok(())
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
            self.compensated.clear();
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
        self.stop_and_discard().await.map(drop)
    }

    async fn reset_to_known_state(&mut self, channel_mask: u32) -> Result<()> {
        let discarded = self.stop_and_discard().await?;
        if discarded > 0 {
            tracing::info!(board = %self.name, discarded, "the board was streaming when the station connected: stopped it and discarded the samples in flight");
        }
        if channel_mask != 0 {
            self.set_input(channel_mask, InputSource::Sensor).await?;
        }
        Ok(())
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

    async fn model_status(&mut self) -> Result<ModelStatus> {
        let request = Request::ModelStatus;
        self.require_v2(&request)?;
        let response = self.exchange(&request).await?;
        expect_model_status(&request, response, &self.name)
    }

    async fn write_model_chunk(&mut self, slot: u8, offset: u32, data: &[u8]) -> Result<()> {
        let request = Request::WriteModel {
            slot,
            offset,
            data: data.to_vec(),
        };
        self.require_v2(&request)?;
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)
    }

    async fn read_model_chunk(&mut self, slot: u8, offset: u32, len: u16) -> Result<Vec<u8>> {
        let request = Request::ReadModel { slot, offset, len };
        self.require_v2(&request)?;
        let response = self.exchange(&request).await?;
        expect_model_data(&request, response, &self.name)
    }

    async fn activate_model(&mut self, slot: u8, image_len: u32, image_crc: u32) -> Result<()> {
        let request = Request::ActivateModel {
            slot,
            image_len,
            image_crc,
        };
        self.require_v2(&request)?;
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)
    }

    async fn set_output(&mut self, mode: OutputMode) -> Result<()> {
        let request = Request::SetOutput(mode);
        if mode == OutputMode::Raw && self.version == Some(1) {
            return Ok(());
        }
        self.require_v2(&request)?;
        let response = self.exchange(&request).await?;
        expect_ack(&request, response, &self.name)
    }

    async fn read_compensated(
        &mut self,
        out: &mut Vec<CompensatedSample>,
        max: usize,
    ) -> Result<()> {
        let deadline = Instant::now() + self.settings.sample_timeout;
        while self.compensated.is_empty() {
            self.fill(deadline, "COMPENSATED").await?;
        }
        let n = self.compensated.len().min(max.max(1));
        out.extend(self.compensated.drain(..n));
        Ok(())
    }

    fn link_stats(&self) -> LinkStats {
        self.decoder.stats()
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
