//! Two image slots (A = 0, B = 1) and their commit records: the NVM layout of `docs/nvm.md`
//! §6 that makes a power cut at any byte of a write leave the previous model active.
//!
//! Each slot is [`MAX_IMAGE_LEN`] bytes of image followed by a 20-byte commit record:
//!
//! ```text
//! commit = "SCAC" ‖ generation u32 ‖ image_len u32 ‖ image_crc u32 ‖ record_crc u32
//! record_crc = CRC-32C(the 16 bytes before it)
//! ```
//!
//! The *active pointer* is the rule, applied at power-up: of the slots whose commit record
//! verifies and whose image has that length and CRC and decodes, the one with the higher
//! generation is active. Writing a slot's first chunk erases its commit record first, and
//! the active slot is never written, so while a new image is being written the old one stays
//! the only valid slot; activation writes the new slot's record (generation = active + 1),
//! and until its last byte is written its CRC fails. [`SlotStore`] models the NVM byte by
//! byte, with an injectable power cut after any number of programmed bytes.

use super::decode::decode;
use super::image::{BlockModel, ImageError, MAX_IMAGE_LEN, crc32c};

/// Bytes of a commit record.
pub const COMMIT_LEN: usize = 20;
const COMMIT_MAGIC: [u8; 4] = *b"SCAC";
/// What an erased NVM byte reads.
pub const ERASED: u8 = 0xFF;

/// A slot's commit record, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Commit {
    /// Higher is newer.
    pub generation: u32,
    /// The committed image's length, bytes.
    pub image_len: u32,
    /// Its CRC-32C (the header's).
    pub image_crc: u32,
}

impl Commit {
    fn encode(&self) -> [u8; COMMIT_LEN] {
        let mut out = [0u8; COMMIT_LEN];
        out[..4].copy_from_slice(&COMMIT_MAGIC);
        out[4..8].copy_from_slice(&self.generation.to_le_bytes());
        out[8..12].copy_from_slice(&self.image_len.to_le_bytes());
        out[12..16].copy_from_slice(&self.image_crc.to_le_bytes());
        let crc = crc32c(&out[..16]);
        out[16..].copy_from_slice(&crc.to_le_bytes());
        out
    }

    fn decode(bytes: &[u8]) -> Option<Self> {
        let word = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
        (bytes.len() == COMMIT_LEN
            && bytes[..4] == COMMIT_MAGIC
            && word(16) == crc32c(&bytes[..16]))
        .then(|| Self {
            generation: word(4),
            image_len: word(8),
            image_crc: word(12),
        })
    }
}

/// The power went while the NVM was being written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("power cut during an NVM write")]
pub struct PowerCut;

/// What [`SlotStore::activate`] refuses.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ActivateError {
    /// The slot's bytes are not the image the host meant, or not a valid image.
    #[error("slot {slot}: {what}")]
    BadImage {
        /// The slot.
        slot: u8,
        /// What is wrong.
        what: String,
    },
    /// The power went during the commit record's write.
    #[error(transparent)]
    PowerCut(#[from] PowerCut),
}

/// The simulated NVM: two slots, byte-addressed, with an optional power cut.
#[derive(Debug, Clone)]
pub struct SlotStore {
    bytes: Vec<u8>,
    /// Bytes that can still be programmed before the power goes (`None`: no cut).
    budget: Option<u64>,
    programmed: u64,
}

impl Default for SlotStore {
    fn default() -> Self {
        Self::new()
    }
}

impl SlotStore {
    /// Erased NVM.
    pub fn new() -> Self {
        Self {
            bytes: vec![ERASED; 2 * (MAX_IMAGE_LEN + COMMIT_LEN)],
            budget: None,
            programmed: 0,
        }
    }

    /// The power goes after `bytes` more bytes are programmed (0: at the next byte).
    pub fn cut_power_after(&mut self, bytes: u64) {
        self.budget = Some(bytes);
    }

    /// No power cut pending (the power came back).
    pub fn restore_power(&mut self) {
        self.budget = None;
    }

    /// Bytes programmed since the store was made (erasing counts as programming).
    pub fn programmed_bytes(&self) -> u64 {
        self.programmed
    }

    fn base(slot: u8) -> usize {
        usize::from(slot) * (MAX_IMAGE_LEN + COMMIT_LEN)
    }

    /// Programs `data` at absolute `at`, one byte at a time, until the power goes.
    fn program(&mut self, at: usize, data: &[u8]) -> Result<(), PowerCut> {
        for (i, &b) in data.iter().enumerate() {
            if let Some(left) = &mut self.budget {
                if *left == 0 {
                    return Err(PowerCut);
                }
                *left -= 1;
            }
            self.bytes[at + i] = b;
            self.programmed += 1;
        }
        Ok(())
    }

    /// The commit record of `slot`, if it verifies.
    pub fn commit(&self, slot: u8) -> Option<Commit> {
        let at = Self::base(slot) + MAX_IMAGE_LEN;
        Commit::decode(&self.bytes[at..at + COMMIT_LEN])
    }

    /// The slot that would boot, its commit and model: the valid slot of the higher
    /// generation (module docs). `None`: no valid model.
    pub fn boot(&self) -> Option<(u8, Commit, BlockModel)> {
        (0..2u8)
            .filter_map(|slot| {
                let commit = self.commit(slot)?;
                let model = self.committed_image(slot, &commit).ok()?;
                Some((slot, commit, model))
            })
            .max_by_key(|(_, commit, _)| commit.generation)
    }

    /// The active slot, if any.
    pub fn active_slot(&self) -> Option<u8> {
        self.boot().map(|(slot, _, _)| slot)
    }

    /// The image a commit record points at, checked and decoded.
    fn committed_image(&self, slot: u8, commit: &Commit) -> Result<BlockModel, ImageError> {
        let len = (commit.image_len as usize).min(MAX_IMAGE_LEN);
        let image = self.read(slot, 0, len);
        let model = decode(image)?;
        let crc = u32::from_le_bytes(image[12..16].try_into().expect("header"));
        if crc != commit.image_crc {
            return Err(ImageError {
                offset: 12,
                what: "the image's CRC is not the committed one".into(),
            });
        }
        Ok(model)
    }

    /// `len` bytes of `slot`'s image area from `offset` (cut at the slot's end).
    pub fn read(&self, slot: u8, offset: usize, len: usize) -> &[u8] {
        let start = offset.min(MAX_IMAGE_LEN);
        let end = offset.saturating_add(len).min(MAX_IMAGE_LEN);
        let base = Self::base(slot.min(1));
        &self.bytes[base + start..base + end]
    }

    /// Writes `data` into `slot`'s image area at `offset`. Writing offset 0 first erases
    /// the slot's commit record, so the slot stops being bootable. The caller refuses the
    /// active slot (a board never overwrites the model it runs on) and data past the slot.
    pub fn write(&mut self, slot: u8, offset: usize, data: &[u8]) -> Result<(), PowerCut> {
        let base = Self::base(slot);
        if offset == 0 {
            self.program(base + MAX_IMAGE_LEN, &[ERASED; COMMIT_LEN])?;
        }
        self.program(base + offset, data)
    }

    /// Makes `slot` active: checks that its first `image_len` bytes are a valid image with
    /// CRC `image_crc`, then writes its commit record with the next generation.
    pub fn activate(
        &mut self,
        slot: u8,
        image_len: u32,
        image_crc: u32,
    ) -> Result<BlockModel, ActivateError> {
        let bad = |what: String| ActivateError::BadImage { slot, what };
        if image_len as usize > MAX_IMAGE_LEN {
            return Err(bad(format!(
                "{image_len} bytes, a slot holds {MAX_IMAGE_LEN}"
            )));
        }
        let image = self.read(slot, 0, image_len as usize);
        let model = decode(image).map_err(|e| bad(e.to_string()))?;
        let crc = u32::from_le_bytes(image[12..16].try_into().expect("a decoded header"));
        if crc != image_crc {
            return Err(bad(format!(
                "its CRC-32C is 0x{crc:08X}, the host sent 0x{image_crc:08X}"
            )));
        }
        let generation = self
            .boot()
            .map_or(1, |(_, c, _)| c.generation.wrapping_add(1).max(1));
        let record = Commit {
            generation,
            image_len,
            image_crc,
        }
        .encode();
        self.program(Self::base(slot) + MAX_IMAGE_LEN, &record)?;
        Ok(model)
    }
}
