//! The host's side of a model write and read over any [`Board`] speaking protocol v2
//! (`docs/protocol.md` §10.4): the image goes into the slot the board does not run on, in
//! chunks each carrying its CRC, is read back byte for byte, and only then activated; the
//! board checks the image's length and CRC-32C once more before writing the commit record.
//! A write that stops anywhere before that leaves the previous model active.

use std::time::{Duration, Instant};

use super::decode::image_len;
use super::image::HEADER_LEN;
use crate::board::{Board, ModelStatus};
use crate::protocol::MAX_MODEL_CHUNK;
use crate::{Error, ErrorKind, Result};

/// What a model write did.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteReport {
    /// The slot written and activated (0 = A, 1 = B).
    pub slot: u8,
    /// The slot that was active before (`None`: the block had no model).
    pub previous: Option<u8>,
    /// The new commit's generation.
    pub generation: u32,
    /// Image bytes.
    pub image_len: usize,
    /// Its CRC-32C.
    pub image_crc: u32,
    /// WRITE_MODEL requests sent.
    pub chunks: usize,
    /// Wall time of the chunk writes.
    pub write_time: Duration,
    /// Wall time of the read-back.
    pub read_time: Duration,
    /// Wall time of the activation and the status check after it.
    pub activate_time: Duration,
}

fn protocol(board: &dyn Board, what: String) -> Error {
    Error::new(ErrorKind::Protocol, format!("{}: {what}", board.describe()))
}

/// The chunk size to use with a board.
fn chunk_len(status: &ModelStatus) -> usize {
    usize::from(status.max_chunk).clamp(1, MAX_MODEL_CHUNK)
}

/// Writes `image` into the inactive slot, reads it back, activates it, and checks the board
/// now reports it active with its CRC.
pub async fn write_image(board: &mut dyn Board, image: &[u8]) -> Result<WriteReport> {
    let status = board.model_status().await?;
    if image.len() < HEADER_LEN || image.len() > status.slot_capacity as usize {
        return Err(protocol(
            board,
            format!(
                "an image of {} bytes does not fit a slot of {} bytes",
                image.len(),
                status.slot_capacity
            ),
        ));
    }
    let slot = match status.active {
        Some(active) => 1 - active,
        None => 0,
    };
    let chunk = chunk_len(&status);
    let started = Instant::now();
    let mut chunks = 0;
    for (k, piece) in image.chunks(chunk).enumerate() {
        board
            .write_model_chunk(slot, (k * chunk) as u32, piece)
            .await?;
        chunks += 1;
    }
    let write_time = started.elapsed();
    let started = Instant::now();
    let read = read_slot(board, slot, image.len(), chunk).await?;
    if let Some(at) = read.iter().zip(image).position(|(r, w)| r != w) {
        return Err(protocol(
            board,
            format!(
                "slot {} read back 0x{:02X} at byte {at}, 0x{:02X} was written: not activated, \
                 the previous model stays active",
                slot_name(slot),
                read[at],
                image[at]
            ),
        ));
    }
    let read_time = started.elapsed();
    let started = Instant::now();
    let crc = u32::from_le_bytes(image[12..16].try_into().expect("the header's CRC"));
    board.activate_model(slot, image.len() as u32, crc).await?;
    let after = board.model_status().await?;
    let activate_time = started.elapsed();
    let now = after.slots[usize::from(slot)];
    if after.active != Some(slot) || now.image_crc != crc || now.image_len as usize != image.len() {
        return Err(protocol(
            board,
            format!(
                "after ACTIVATE_MODEL of slot {} the board reports active slot {:?} with CRC \
                 0x{:08X}, {} bytes (expected 0x{crc:08X}, {} bytes)",
                slot_name(slot),
                after.active.map(slot_name),
                now.image_crc,
                now.image_len,
                image.len()
            ),
        ));
    }
    Ok(WriteReport {
        slot,
        previous: status.active,
        generation: now.generation,
        image_len: image.len(),
        image_crc: crc,
        chunks,
        write_time,
        read_time,
        activate_time,
    })
}

/// `len` bytes of `slot`, in chunks of `chunk`.
async fn read_slot(board: &mut dyn Board, slot: u8, len: usize, chunk: usize) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(len);
    while out.len() < len {
        let want = (len - out.len()).min(chunk) as u16;
        let data = board.read_model_chunk(slot, out.len() as u32, want).await?;
        if data.len() != usize::from(want) {
            return Err(protocol(
                board,
                format!(
                    "READ_MODEL of {want} bytes at {} of slot {} returned {}",
                    out.len(),
                    slot_name(slot),
                    data.len()
                ),
            ));
        }
        out.extend_from_slice(&data);
    }
    Ok(out)
}

/// The image the board runs on, read back whole and checked against the CRC the board
/// reports for it; `None` when the block has no valid model.
pub async fn read_active_image(board: &mut dyn Board) -> Result<Option<Vec<u8>>> {
    let status = board.model_status().await?;
    let Some(slot) = status.active else {
        return Ok(None);
    };
    let chunk = chunk_len(&status);
    let header = read_slot(board, slot, HEADER_LEN, chunk).await?;
    let len = image_len(&header)
        .map_err(|e| protocol(board, format!("active slot {}: {e}", slot_name(slot))))?;
    let image = read_slot(board, slot, len, chunk).await?;
    let reported = status.slots[usize::from(slot)];
    let crc = u32::from_le_bytes(image[12..16].try_into().expect("a header"));
    let computed = super::image::crc32c_parts(&[&image[..12], &image[HEADER_LEN..]]);
    if crc != reported.image_crc || crc != computed || len != reported.image_len as usize {
        return Err(protocol(
            board,
            format!(
                "active slot {} read back {len} bytes with CRC 0x{crc:08X} (computed \
                 0x{computed:08X}); the board reports {} bytes, 0x{:08X}",
                slot_name(slot),
                reported.image_len,
                reported.image_crc
            ),
        ));
    }
    Ok(Some(image))
}

/// `A` or `B`.
pub fn slot_name(slot: u8) -> &'static str {
    if slot == 0 { "A" } else { "B" }
}
