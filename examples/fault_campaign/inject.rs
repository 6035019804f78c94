//! Disconnects the campaign injects: a byte stream that ends after a byte count, and a board
//! wrapper that pulls the plug (drops the simulated block's server) before a given request.
//!
//! Both only cut the link; the error the station sees comes from the real transport code
//! (end of stream, a closed pty, a gone slcan adapter), not from here.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::task::{Context, Poll};

use async_trait::async_trait;
use strapcal_drivers::{Board, ChannelCoefficients, Identity, InputSource, LinkStats, Sample};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A shared counter and a "has struck" flag, readable while the stream is in use.
#[derive(Debug, Clone, Default)]
pub struct CutMeter {
    read_bytes: Arc<AtomicU64>,
    struck: Arc<AtomicBool>,
}

impl CutMeter {
    /// Bytes the host has read so far.
    pub fn read_bytes(&self) -> u64 {
        self.read_bytes.load(Ordering::SeqCst)
    }

    /// Whether the host has seen the cut (an end of stream or a refused write).
    pub fn struck(&self) -> bool {
        self.struck.load(Ordering::SeqCst)
    }
}

/// The host's end of a byte stream that ends after `cut_after_bytes` bytes read (never with
/// `None`): reads deliver at most that many bytes, then end of stream; writes after the cut
/// fail with a broken pipe, as on an unplugged USB-serial adapter.
pub struct CutStream<S> {
    inner: S,
    cut_after_bytes: Option<u64>,
    meter: CutMeter,
}

impl<S> CutStream<S> {
    /// Wraps `inner`.
    pub fn new(inner: S, cut_after_bytes: Option<u64>) -> Self {
        Self {
            inner,
            cut_after_bytes,
            meter: CutMeter::default(),
        }
    }

    /// The stream's meter (clone it before handing the stream over).
    pub fn meter(&self) -> CutMeter {
        self.meter.clone()
    }

    fn remaining(&self) -> Option<u64> {
        self.cut_after_bytes
            .map(|cut| cut.saturating_sub(self.meter.read_bytes()))
    }
}

impl<S: AsyncRead + Unpin> AsyncRead for CutStream<S> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let limit = match self.remaining() {
            Some(0) => {
                self.meter.struck.store(true, Ordering::SeqCst);
                return Poll::Ready(Ok(()));
            }
            Some(n) => usize::try_from(n)
                .unwrap_or(usize::MAX)
                .min(buf.remaining()),
            None => buf.remaining(),
        };
        let mut limited = ReadBuf::new(buf.initialize_unfilled_to(limit));
        let poll = Pin::new(&mut self.inner).poll_read(cx, &mut limited);
        let n = limited.filled().len();
        buf.advance(n);
        self.meter.read_bytes.fetch_add(n as u64, Ordering::SeqCst);
        poll
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for CutStream<S> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        if self.remaining() == Some(0) {
            self.meter.struck.store(true, Ordering::SeqCst);
            return Poll::Ready(Err(io::Error::new(
                io::ErrorKind::BrokenPipe,
                "the fault campaign cut the link",
            )));
        }
        Pin::new(&mut self.inner).poll_write(cx, data)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// A transport counter read from another place than its owner (bytes read, bus frames).
pub type Meter = Arc<dyn Fn() -> u64 + Send + Sync>;

/// Something whose drop unplugs a simulated block (its pty server, its slcan adapter).
pub type Plug = Box<dyn Send>;

/// What a [`FaultBoard`] counted, and when the plug was pulled.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BoardCounts {
    /// Requests made (every `Board` method but `read_samples`).
    pub requests: u64,
    /// Samples handed to the station.
    pub samples: u64,
    /// The transport meter's reading when IDENTIFY returned (bytes read, frames on the bus).
    pub meter_at_identify: u64,
    /// The meter's reading when the last request was made.
    pub meter_at_last_request: u64,
    /// Whether the plug was pulled.
    pub pulled: bool,
}

/// A board wrapper that counts requests and samples, reads a transport meter after IDENTIFY,
/// and drops `plug` just before request number `pull_before_request` (0 = IDENTIFY).
pub struct FaultBoard {
    inner: Box<dyn Board>,
    plug: Option<Plug>,
    pull_before_request: Option<u64>,
    meter: Option<Meter>,
    counts: BoardCounts,
}

impl FaultBoard {
    /// Wraps `inner`; `plug` keeps its simulated block alive until pulled.
    pub fn new(inner: Box<dyn Board>, plug: Option<Plug>) -> Self {
        Self {
            inner,
            plug,
            pull_before_request: None,
            meter: None,
            counts: BoardCounts::default(),
        }
    }

    /// Pulls the plug just before request number `request` (0-based, 0 = IDENTIFY).
    pub fn pull_before_request(mut self, request: u64) -> Self {
        self.pull_before_request = Some(request);
        self
    }

    /// Reads `meter` when IDENTIFY returns.
    pub fn with_meter(mut self, meter: Meter) -> Self {
        self.meter = Some(meter);
        self
    }

    /// What was counted so far.
    pub fn counts(&self) -> BoardCounts {
        self.counts
    }

    fn before_request(&mut self) {
        if self.pull_before_request == Some(self.counts.requests) && self.plug.is_some() {
            self.plug = None;
            self.counts.pulled = true;
        }
        self.counts.requests += 1;
        if let Some(meter) = &self.meter {
            self.counts.meter_at_last_request = meter();
        }
    }
}

#[async_trait]
impl Board for FaultBoard {
    async fn identify(&mut self) -> strapcal_drivers::Result<Identity> {
        self.before_request();
        let identity = self.inner.identify().await;
        if let Some(meter) = &self.meter {
            self.counts.meter_at_identify = meter();
        }
        identity
    }

    async fn configure(
        &mut self,
        sample_rate_hz: u32,
        channel_mask: u32,
    ) -> strapcal_drivers::Result<()> {
        self.before_request();
        self.inner.configure(sample_rate_hz, channel_mask).await
    }

    async fn set_input(
        &mut self,
        channel_mask: u32,
        input: InputSource,
    ) -> strapcal_drivers::Result<()> {
        self.before_request();
        self.inner.set_input(channel_mask, input).await
    }

    async fn start_stream(&mut self) -> strapcal_drivers::Result<()> {
        self.before_request();
        self.inner.start_stream().await
    }

    async fn stop_stream(&mut self) -> strapcal_drivers::Result<()> {
        self.before_request();
        self.inner.stop_stream().await
    }

    async fn read_samples(
        &mut self,
        out: &mut Vec<Sample>,
        max: usize,
    ) -> strapcal_drivers::Result<()> {
        let before = out.len();
        let result = self.inner.read_samples(out, max).await;
        self.counts.samples += (out.len() - before) as u64;
        result
    }

    async fn write_coefficients(
        &mut self,
        coefficients: &[ChannelCoefficients],
    ) -> strapcal_drivers::Result<()> {
        self.before_request();
        self.inner.write_coefficients(coefficients).await
    }

    async fn read_coefficients(&mut self) -> strapcal_drivers::Result<Vec<ChannelCoefficients>> {
        self.before_request();
        self.inner.read_coefficients().await
    }

    fn link_stats(&self) -> LinkStats {
        self.inner.link_stats()
    }

    fn describe(&self) -> String {
        self.inner.describe()
    }
}
