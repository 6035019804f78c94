//! The simulated board's firmware on a byte stream: protocol v1 framing around [`SimDevice`].
//!
//! Served over an in-process `tokio::io::duplex` pipe ([`super::in_process`]) or a
//! pseudo-terminal ([`super::PtyBoardServer`]). Requests are answered in order; while
//! streaming, SAMPLES frames are written in batches between requests.
//!
//! Clock: with [`Pacing::Simulated`] the board's clock advances 1/rate per sample and
//! samples are produced as fast as the host takes them (the link's back-pressure paces
//! them), so a 10-minute procedure runs in a fraction of a second. [`Pacing::RealTime`]
//! sends them at the configured rate, as real hardware would.

use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;

use super::device::{Reply, SimDevice};
use crate::protocol::{DeviceDecoder, Request};

/// How the simulated board's clock relates to wall time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Pacing {
    /// Samples as fast as the host reads them; board time is simulated.
    #[default]
    Simulated,
    /// Samples at the configured rate in wall time.
    RealTime,
}

const BATCH: usize = 64;

/// Runs the firmware on `stream` until the host closes it or an injected fault unplugs it.
pub async fn serve<S>(mut device: SimDevice, stream: S, pacing: Pacing) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Send + 'static,
{
    let (mut reader, mut writer) = tokio::io::split(stream);
    let (tx, mut rx) = mpsc::channel::<Vec<u8>>(64);
    let reader_task = tokio::spawn(async move {
        let mut buf = vec![0u8; 4096];
        loop {
            match reader.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if tx.send(buf[..n].to_vec()).await.is_err() {
                        break;
                    }
                }
            }
        }
    });
    let mut decoder = DeviceDecoder::new();
    let mut requests = Vec::new();
    let mut out = Vec::with_capacity(BATCH * 64);
    let result = 'serve: loop {
        let bytes = if device.is_streaming() {
            match rx.try_recv() {
                Ok(bytes) => Some(bytes),
                Err(mpsc::error::TryRecvError::Empty) => None,
                Err(mpsc::error::TryRecvError::Disconnected) => break Ok(()),
            }
        } else {
            match rx.recv().await {
                Some(bytes) => Some(bytes),
                None => break Ok(()),
            }
        };
        out.clear();
        if let Some(bytes) = bytes {
            decoder.push(&bytes, &mut requests);
            for request in requests.drain(..) {
                if let (Ok(Request::WriteCoefficients(_)), Some(ms)) =
                    (&request, device.spec().faults.nvm_write_ms)
                {
                    // The NVM write takes wall time; what came before it goes out first.
                    if let Err(e) = writer.write_all(&out).await {
                        break 'serve Err(e);
                    }
                    out.clear();
                    tokio::time::sleep(Duration::from_millis(ms)).await;
                }
                let reply = match request {
                    Ok(request) => device.handle(request),
                    Err(e) => Reply::Send(e.to_nack()),
                };
                if let Reply::Send(response) = reply {
                    response.write_frame(&mut out);
                }
            }
        }
        let mut produced = 0usize;
        while produced < BATCH {
            match device.next_frame() {
                Some(frame) => {
                    frame.write_frame(&mut out);
                    produced += 1;
                }
                None => break,
            }
        }
        if !out.is_empty()
            && let Err(e) = writer.write_all(&out).await
        {
            break Err(e);
        }
        if device.is_unplugged() {
            tracing::info!(serial = %device.spec().serial, "simulated block unplugged (injected fault)");
            break Ok(());
        }
        if pacing == Pacing::RealTime && produced > 0 {
            let rate = f64::from(device.sample_rate_hz().max(1));
            tokio::time::sleep(Duration::from_secs_f64(produced as f64 / rate)).await;
        } else if produced > 0 {
            tokio::task::yield_now().await;
        }
    };
    reader_task.abort();
    let _ = writer.shutdown().await;
    result
}
