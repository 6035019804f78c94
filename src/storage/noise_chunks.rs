//! A noise run's raw recording, streamed: a header per channel written when the recording
//! starts, then fixed-size chunks of codes written in batches as they arrive, read back one
//! chunk at a time (tables of `migrations/20261216000200_noise_chunks.sql`). Nothing here
//! holds more than a chunk per reader, whatever the duration.
//!
//! A recording whose channels have an analysis row (`noise_channels`) is complete; one
//! without (the run failed or aborted while recording) is partial: kept, exported on
//! request, never analysed.

use sqlx::FromRow;

use super::write::require_running;
use super::{StorageError, Store};

/// Samples per chunk of a new recording (a 64 KiB blob).
pub const CHUNK_SAMPLES: usize = 16_384;

/// One channel of a recording, as written when the recording starts.
#[derive(Debug, Clone)]
pub struct NoiseRecordingHeader {
    /// Board channel index.
    pub channel_index: u32,
    /// Channel name.
    pub channel: String,
    /// `"zero"` or `"sensor"`.
    pub input: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Volts per ADC code.
    pub volts_per_code: f64,
}

/// One chunk of one channel: samples `seq · chunk_samples …` as raw codes.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseChunk {
    /// Board channel index.
    pub channel_index: u32,
    /// Chunk number.
    pub seq: u64,
    /// The codes (the recording's chunk size, fewer only for a channel's last chunk).
    pub codes: Vec<i32>,
}

/// One channel of a stored recording.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct RecordedChannel {
    /// Board channel index.
    pub channel_index: i64,
    /// Channel name.
    #[sqlx(rename = "channel_name")]
    pub channel: String,
    /// `"zero"` or `"sensor"`.
    pub input: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Volts per ADC code.
    pub volts_per_code: f64,
    /// Samples per chunk.
    pub chunk_samples: i64,
    /// Samples stored (the sum over its chunks).
    pub samples: i64,
    /// Chunks stored.
    pub chunks: i64,
    /// Whether the recording was completed and analysed (else it is partial).
    pub complete: bool,
}

impl Store {
    /// Starts the recording of running run `run_id`: one header per channel, all or none.
    pub async fn begin_noise_recording(
        &self,
        run_id: i64,
        channels: &[NoiseRecordingHeader],
    ) -> Result<(), StorageError> {
        let action = || format!("starting the noise recording of run {run_id}");
        let mut tx = self.begin_write(&action).await?;
        require_running(&mut tx, run_id, "starting its noise recording").await?;
        for c in channels {
            sqlx::query(
                "INSERT INTO noise_recordings (run_id, channel_index, channel_name, input,
                                               rate_hz, volts_per_code, chunk_samples)
                 VALUES (?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(i64::from(c.channel_index))
            .bind(&c.channel)
            .bind(&c.input)
            .bind(c.rate_hz)
            .bind(c.volts_per_code)
            .bind(CHUNK_SAMPLES as i64)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))
    }

    /// Appends `chunks` to the recording of running run `run_id` in one transaction.
    pub async fn add_noise_chunks(
        &self,
        run_id: i64,
        chunks: &[NoiseChunk],
    ) -> Result<(), StorageError> {
        let action = || format!("storing noise recording chunks of run {run_id}");
        let mut tx = self.begin_write(&action).await?;
        require_running(&mut tx, run_id, "adding to its noise recording").await?;
        let mut blob = Vec::with_capacity(4 * CHUNK_SAMPLES);
        for c in chunks {
            if c.codes.is_empty() || c.codes.len() > CHUNK_SAMPLES {
                return Err(StorageError::InvalidRecord {
                    what: format!(
                        "noise chunk {} of channel {} of run {run_id}",
                        c.seq, c.channel_index
                    ),
                    problem: format!("{} samples (1 … {CHUNK_SAMPLES} per chunk)", c.codes.len()),
                });
            }
            blob.clear();
            blob.extend(c.codes.iter().flat_map(|code| code.to_le_bytes()));
            sqlx::query(
                "INSERT INTO noise_chunks (run_id, channel_index, seq, samples, codes)
                 VALUES (?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(i64::from(c.channel_index))
            .bind(c.seq as i64)
            .bind(c.codes.len() as i64)
            .bind(&blob[..])
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))
    }

    /// The channels of run `run_id`'s recording in channel-index order (empty if it has none).
    pub async fn noise_recorded_channels(
        &self,
        run_id: i64,
    ) -> Result<Vec<RecordedChannel>, StorageError> {
        sqlx::query_as(
            "SELECT r.channel_index, r.channel_name, r.input, r.rate_hz, r.volts_per_code,
                    r.chunk_samples,
                    (SELECT coalesce(sum(k.samples), 0) FROM noise_chunks AS k
                     WHERE k.run_id = r.run_id AND k.channel_index = r.channel_index) AS samples,
                    (SELECT count(*) FROM noise_chunks AS k
                     WHERE k.run_id = r.run_id AND k.channel_index = r.channel_index) AS chunks,
                    EXISTS (SELECT 1 FROM noise_channels AS c
                            WHERE c.run_id = r.run_id AND c.channel_index = r.channel_index)
                        AS complete
             FROM noise_recordings AS r WHERE r.run_id = ? ORDER BY r.channel_index",
        )
        .bind(run_id)
        .fetch_all(&self.pool)
        .await
        .map_err(|e| StorageError::query(format!("reading the noise recording of run {run_id}"), e))
    }

    /// Chunk `seq` of `channel`'s recording in run `run_id`, checked against the chunk size
    /// (`last`: the channel's last chunk, which may be shorter).
    pub async fn noise_chunk(
        &self,
        run_id: i64,
        channel: &RecordedChannel,
        seq: u64,
    ) -> Result<Vec<i32>, StorageError> {
        let what = || {
            format!(
                "noise chunk {seq} of channel {} of run {run_id}",
                channel.channel
            )
        };
        let blob: Option<Vec<u8>> = sqlx::query_scalar(
            "SELECT codes FROM noise_chunks WHERE run_id = ? AND channel_index = ? AND seq = ?",
        )
        .bind(run_id)
        .bind(channel.channel_index)
        .bind(seq as i64)
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| StorageError::query(format!("reading {}", what()), e))?;
        let Some(blob) = blob else {
            return Err(StorageError::Corrupt {
                what: what(),
                problem: format!("missing ({} chunks are counted)", channel.chunks),
            });
        };
        let size = channel.chunk_samples as usize;
        let last = seq + 1 == channel.chunks as u64;
        let samples = blob.len() / 4;
        if blob.len() % 4 != 0 || samples == 0 || samples > size || (!last && samples != size) {
            return Err(StorageError::Corrupt {
                what: what(),
                problem: format!("{} bytes (chunks hold {size} codes of 4 bytes)", blob.len()),
            });
        }
        Ok(blob
            .chunks_exact(4)
            .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    }
}
