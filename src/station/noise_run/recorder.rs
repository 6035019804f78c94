//! The raw recording of a noise run, streamed to storage while it runs: the codes of every
//! channel are cut into chunks of [`CHUNK_SAMPLES`], and full chunks are written in batches
//! between two reads from the board. At most a batch of chunks per channel is held, whatever
//! the duration. Whatever arrived is stored on every path, so a run that fails or aborts
//! keeps its partial recording.
//!
//! The acquisition (`acquire::stream`) hands samples to a synchronous sink, so the writes
//! happen in [`Draining`], a [`Board`] that stores the pending chunks before each read it
//! passes on to the real board.

use std::sync::{Mutex, PoisonError};

use async_trait::async_trait;
use strapcal_drivers::{
    Board, ChannelCoefficients, ErrorKind, Identity, InputSource, LinkStats, Sample,
};

use super::super::acquire::{BoardContext, Stream, stream};
use super::super::error::RunError;
use super::super::progress::Progress;
use crate::storage::{CHUNK_SAMPLES, NoiseChunk, StorageError, Store};

/// Full chunks per channel written in one transaction.
const BATCH_CHUNKS: usize = 4;

/// The chunks being filled and those waiting to be written.
#[derive(Debug)]
struct Pending {
    channels: Vec<u32>,
    filling: Vec<Vec<i32>>,
    next_seq: u64,
    full: Vec<NoiseChunk>,
}

impl Pending {
    fn new(channels: &[usize]) -> Self {
        Self {
            channels: channels.iter().map(|&c| c as u32).collect(),
            filling: channels
                .iter()
                .map(|_| Vec::with_capacity(CHUNK_SAMPLES))
                .collect(),
            next_seq: 0,
            full: Vec::new(),
        }
    }

    /// Appends one sample (one code per channel; `acquire` checked the width).
    fn push(&mut self, codes: &[i32]) {
        for (chunk, &code) in self.filling.iter_mut().zip(codes) {
            chunk.push(code);
        }
        if self
            .filling
            .first()
            .is_some_and(|c| c.len() == CHUNK_SAMPLES)
        {
            self.cut();
        }
    }

    /// Moves the chunks being filled (if not empty) to the ones waiting.
    fn cut(&mut self) {
        if self.filling.first().is_none_or(Vec::is_empty) {
            return;
        }
        for (chunk, &channel_index) in self.filling.iter_mut().zip(&self.channels) {
            self.full.push(NoiseChunk {
                channel_index,
                seq: self.next_seq,
                codes: std::mem::replace(chunk, Vec::with_capacity(CHUNK_SAMPLES)),
            });
        }
        self.next_seq += 1;
    }
}

/// A board whose every read first stores the recording's waiting chunks.
struct Draining<'a> {
    inner: &'a mut dyn Board,
    pending: &'a Mutex<Pending>,
    store: &'a Store,
    run_id: i64,
    /// The storage error that stopped the recording, if one did.
    failed: Option<StorageError>,
}

impl Draining<'_> {
    /// Writes the waiting chunks if there are at least `batch` per channel.
    async fn drain(&mut self, batch: usize) -> Result<(), StorageError> {
        let chunks = {
            let mut p = self.pending.lock().unwrap_or_else(PoisonError::into_inner);
            if p.full.is_empty() || p.full.len() < batch * p.channels.len() {
                return Ok(());
            }
            std::mem::take(&mut p.full)
        };
        self.store.add_noise_chunks(self.run_id, &chunks).await
    }
}

#[async_trait]
impl Board for Draining<'_> {
    async fn identify(&mut self) -> strapcal_drivers::Result<Identity> {
        self.inner.identify().await
    }
    async fn configure(&mut self, rate_hz: u32, mask: u32) -> strapcal_drivers::Result<()> {
        self.inner.configure(rate_hz, mask).await
    }
    async fn set_input(&mut self, mask: u32, input: InputSource) -> strapcal_drivers::Result<()> {
        self.inner.set_input(mask, input).await
    }
    async fn start_stream(&mut self) -> strapcal_drivers::Result<()> {
        self.inner.start_stream().await
    }
    async fn stop_stream(&mut self) -> strapcal_drivers::Result<()> {
        self.inner.stop_stream().await
    }
    async fn read_samples(
        &mut self,
        out: &mut Vec<Sample>,
        max: usize,
    ) -> strapcal_drivers::Result<()> {
        if let Err(e) = self.drain(BATCH_CHUNKS).await {
            let message = format!("the noise recording could not be stored: {e}");
            self.failed = Some(e);
            return Err(strapcal_drivers::Error::new(ErrorKind::Io, message));
        }
        self.inner.read_samples(out, max).await
    }
    async fn write_coefficients(
        &mut self,
        coefficients: &[ChannelCoefficients],
    ) -> strapcal_drivers::Result<()> {
        self.inner.write_coefficients(coefficients).await
    }
    async fn read_coefficients(&mut self) -> strapcal_drivers::Result<Vec<ChannelCoefficients>> {
        self.inner.read_coefficients().await
    }
    fn link_stats(&self) -> LinkStats {
        self.inner.link_stats()
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// Streams `what` from `board` into the chunks of run `run_id`'s recording (its headers are
/// already stored). The outer error is storage failing; the inner one the run's.
pub(super) async fn record_to_store(
    board: &mut dyn Board,
    ctx: &BoardContext,
    what: &Stream<'_>,
    store: &Store,
    run_id: i64,
    progress: &dyn Progress,
) -> Result<Result<(), RunError>, StorageError> {
    let pending = Mutex::new(Pending::new(&ctx.channels));
    let mut draining = Draining {
        inner: board,
        pending: &pending,
        store,
        run_id,
        failed: None,
    };
    let result = stream(&mut draining, ctx, what, progress, &mut |codes, _| {
        pending
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(codes);
        Ok(())
    })
    .await;
    if let Some(e) = draining.failed.take() {
        return Err(e);
    }
    // Keep what arrived, complete or not.
    pending.lock().unwrap_or_else(PoisonError::into_inner).cut();
    draining.drain(1).await?;
    Ok(result)
}
