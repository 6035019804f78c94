//! The Allan/Hadamard analysis of a stored recording in bounded memory: one forward cursor
//! per offset [`OctavePass::offsets`] asks for, each reading the channel's chunks in order
//! (chunks two cursors are on at once are read once and shared), feeding the pass the prefix
//! sums of the codes. Memory: a chunk per cursor at most (≈ 50 × 64 KiB), whatever the
//! duration; time: one read of the recording per distinct chunk a cursor enters.

use std::collections::HashMap;
use std::sync::{Arc, Weak};

use strapcal_procedures::allan::{ChannelNoise, OctavePass};

use super::super::progress::Progress;
use crate::storage::{RecordedChannel, StorageError, Store};

/// The chunks of one channel, read once while some cursor is on them.
struct Chunks<'a> {
    store: &'a Store,
    run_id: i64,
    channel: &'a RecordedChannel,
    live: HashMap<u64, Weak<[i32]>>,
}

impl Chunks<'_> {
    async fn get(&mut self, seq: u64) -> Result<Arc<[i32]>, StorageError> {
        if let Some(chunk) = self.live.get(&seq).and_then(Weak::upgrade) {
            return Ok(chunk);
        }
        let chunk: Arc<[i32]> = self
            .store
            .noise_chunk(self.run_id, self.channel, seq)
            .await?
            .into();
        if self.live.len() > 256 {
            self.live.retain(|_, w| w.strong_count() > 0);
        }
        self.live.insert(seq, Arc::downgrade(&chunk));
        Ok(chunk)
    }
}

/// A forward reader: `pos` is the index of the next code it adds to its prefix sum.
struct Cursor {
    pos: usize,
    seq: u64,
    chunk: Option<Arc<[i32]>>,
}

fn corrupt(run_id: i64, channel: &RecordedChannel, problem: String) -> StorageError {
    StorageError::Corrupt {
        what: format!(
            "noise recording of run {run_id} channel {}",
            channel.channel
        ),
        problem,
    }
}

/// The prefix sums S_o (sum of the first o codes, wrapping) at every offset o, ascending.
async fn prefix_sums_at(
    chunks: &mut Chunks<'_>,
    offsets: &[usize],
) -> Result<Vec<i64>, StorageError> {
    let n = chunks.channel.samples as usize;
    let mut out = Vec::with_capacity(offsets.len());
    let (mut sum, mut done, mut seq) = (0i64, 0usize, 0u64);
    loop {
        while out.len() < offsets.len() && offsets[out.len()] == done {
            out.push(sum);
        }
        if out.len() == offsets.len() || done >= n {
            break;
        }
        let chunk = chunks.get(seq).await?;
        let take = (offsets[offsets.len() - 1] - done).min(chunk.len());
        for &code in &chunk[..take] {
            while out.len() < offsets.len() && offsets[out.len()] == done {
                out.push(sum);
            }
            sum = sum.wrapping_add(i64::from(code));
            done += 1;
        }
        seq += 1;
    }
    if out.len() != offsets.len() {
        return Err(corrupt(
            chunks.run_id,
            chunks.channel,
            format!("{done} samples read of the {n} counted"),
        ));
    }
    Ok(out)
}

/// Runs `pass` over `channel`'s stored recording in run `run_id`; the curves in volts,
/// intervals at `confidence`. `progress` counts the steps.
pub(super) async fn analyse(
    store: &Store,
    run_id: i64,
    channel: &RecordedChannel,
    mut pass: OctavePass,
    confidence: f64,
    progress: &dyn Progress,
) -> Result<ChannelNoise, StorageError> {
    let n = pass.samples();
    if channel.samples as usize != n {
        return Err(corrupt(
            run_id,
            channel,
            format!("{} samples stored, {n} recorded", channel.samples),
        ));
    }
    let size = channel.chunk_samples as usize;
    let mut chunks = Chunks {
        store,
        run_id,
        channel,
        live: HashMap::new(),
    };
    let offsets = pass.offsets().to_vec();
    let mut sums = prefix_sums_at(&mut chunks, &offsets).await?;
    let mut cursors: Vec<Cursor> = offsets
        .iter()
        .map(|&pos| Cursor {
            pos,
            seq: 0,
            chunk: None,
        })
        .collect();
    let steps = pass.steps();
    progress.begin(&format!("noise analysis {}", channel.channel), steps as u64);
    let mut j = 0;
    while j < steps {
        // Load every live cursor's chunk; run as far as none crosses a chunk's end.
        let mut run = steps - j;
        for cursor in cursors.iter_mut().filter(|c| c.pos < n) {
            let seq = (cursor.pos / size) as u64;
            if cursor.chunk.is_none() || cursor.seq != seq {
                cursor.chunk = Some(chunks.get(seq).await?);
                cursor.seq = seq;
            }
            let len = cursor.chunk.as_ref().map_or(0, |c| c.len());
            let end = seq as usize * size + len;
            if end <= cursor.pos {
                return Err(corrupt(
                    run_id,
                    channel,
                    format!("sample {} is missing", cursor.pos),
                ));
            }
            run = run.min(end - cursor.pos);
        }
        let live: Vec<(usize, &[i32])> = cursors
            .iter()
            .enumerate()
            .filter(|(_, c)| c.pos < n)
            .filter_map(|(k, c)| {
                let start = c.pos - c.seq as usize * size;
                c.chunk
                    .as_ref()
                    .map(|chunk| (k, &chunk[start..start + run]))
            })
            .collect();
        for t in 0..run {
            pass.push(&sums)
                .map_err(|e| corrupt(run_id, channel, e.to_string()))?;
            for &(k, codes) in &live {
                sums[k] = sums[k].wrapping_add(i64::from(codes[t]));
            }
        }
        for cursor in cursors.iter_mut().filter(|c| c.pos < n) {
            cursor.pos += run;
        }
        j += run;
        progress.advance(run as u64);
    }
    pass.finish(channel.volts_per_code, "V", confidence)
        .map_err(|e| corrupt(run_id, channel, e.to_string()))
}
