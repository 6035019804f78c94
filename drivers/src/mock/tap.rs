//! A recording tap between a host and the simulated firmware, for tests and diagnostics.
//!
//! [`tapped_in_process`] is [`super::in_process`] with a proxy in the middle: every byte the
//! host sends is kept ([`Tap::host_bytes`]) and decoded ([`Tap::requests`]), and every
//! payload the board sends passes through a rewrite hook first, which may change it (a board
//! of another protocol version, a malformed IDENTITY, an unknown NACK code) or drop it (a lost
//! answer). The host side is the ordinary [`StreamBoard`], so what a test sees is what the
//! station does.

use std::sync::{Arc, Mutex, PoisonError};

use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

use super::device::SimDevice;
use super::firmware::{Pacing, serve};
use crate::protocol::frame::{FrameDecoder, MAX_PAYLOAD_LEN, encode_frame};
use crate::protocol::{DeviceDecoder, Request};
use crate::transport::{LinkSettings, StreamBoard};

/// What the host sent through a tap.
#[derive(Debug, Clone, Default)]
pub struct Tap {
    seen: Arc<Mutex<Seen>>,
}

#[derive(Debug, Default)]
struct Seen {
    bytes: Vec<u8>,
    requests: Vec<Request>,
}

impl Tap {
    fn with<T>(&self, f: impl FnOnce(&mut Seen) -> T) -> T {
        f(&mut self.seen.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// Every byte the host sent, in order.
    pub fn host_bytes(&self) -> Vec<u8> {
        self.with(|s| s.bytes.clone())
    }

    /// Every request the host sent that decoded, in order.
    pub fn requests(&self) -> Vec<Request> {
        self.with(|s| s.requests.clone())
    }
}

/// Rewrites one board payload (type byte + body) in place; `false` drops it.
pub type Rewrite = Box<dyn FnMut(&mut Vec<u8>) -> bool + Send>;

/// The simulated block behind protocol v1 on an in-process pipe, with a tap in between that
/// records the host's requests and passes the board's payloads through `rewrite`. Needs a
/// tokio runtime.
pub fn tapped_in_process(
    device: SimDevice,
    link: LinkSettings,
    mut rewrite: Rewrite,
) -> (StreamBoard<DuplexStream>, Tap) {
    let (host, tap_host_side) = tokio::io::duplex(64 * 1024);
    let (tap_board_side, board) = tokio::io::duplex(64 * 1024);
    let name = format!("mock:tapped ({})", device.spec().serial);
    tokio::spawn(serve(device, board, Pacing::Simulated));
    let tap = Tap::default();
    let (mut from_host, mut to_host) = tokio::io::split(tap_host_side);
    let (mut from_board, mut to_board) = tokio::io::split(tap_board_side);
    let recorder = tap.clone();
    tokio::spawn(async move {
        let mut decoder = DeviceDecoder::new();
        let mut decoded = Vec::new();
        let mut buf = vec![0u8; 4096];
        while let Ok(n @ 1..) = from_host.read(&mut buf).await {
            decoder.push(&buf[..n], &mut decoded);
            recorder.with(|s| {
                s.bytes.extend_from_slice(&buf[..n]);
                s.requests.extend(decoded.drain(..).filter_map(Result::ok));
            });
            if to_board.write_all(&buf[..n]).await.is_err() {
                break;
            }
        }
    });
    tokio::spawn(async move {
        let mut frames = FrameDecoder::new(MAX_PAYLOAD_LEN);
        let mut out = Vec::new();
        let mut buf = vec![0u8; 16 * 1024];
        while let Ok(n @ 1..) = from_board.read(&mut buf).await {
            out.clear();
            frames.push(&buf[..n], &mut |payload| {
                let mut payload = payload.to_vec();
                if rewrite(&mut payload) {
                    encode_frame(&payload, &mut out);
                }
            });
            if to_host.write_all(&out).await.is_err() {
                break;
            }
        }
    });
    (StreamBoard::new(host, name, link), tap)
}
