//! Fuzz body of the NVM image reader (`strapcal_drivers::nvm::decode`) and what a board does
//! with an image: decode arbitrary bytes; a decoded model re-encodes to bytes that decode to
//! the same model; the board-side compensation of any codes never panics; and the A/B slots
//! take the bytes as a write and refuse or activate them without panicking.
//!
//! Shared by `fuzz/fuzz_targets/nvm_image.rs` and `drivers/tests/fuzz_replay.rs`. Input: the
//! image bytes (the corpus seeds are images strapcal wrote, `fuzz/seed_corpus.py`).

use strapcal_drivers::nvm::slots::SlotStore;
use strapcal_drivers::nvm::{Compensator, MAX_IMAGE_LEN, decode};

pub fn run(data: &[u8]) {
    if let Ok(model) = decode(data) {
        let again = model.encode().expect("a decoded model encodes");
        assert_eq!(
            decode(&again).as_ref(),
            Ok(&model),
            "encode ∘ decode is the identity"
        );
        if let Ok(c) = Compensator::new(model, 24, 10.24) {
            let codes: Vec<i32> = data
                .chunks(4)
                .take(32)
                .map(|b| {
                    let mut w = [0u8; 4];
                    w[..b.len()].copy_from_slice(b);
                    i32::from_le_bytes(w)
                })
                .collect();
            let out = c.compensate(&codes);
            let _ = out.status;
        }
    }
    if data.len() <= MAX_IMAGE_LEN {
        let mut slots = SlotStore::new();
        slots.write(1, 0, data).expect("no power cut armed");
        let crc = data
            .get(12..16)
            .map_or(0, |b| u32::from_le_bytes(b.try_into().expect("4 bytes")));
        let activated = slots.activate(1, data.len() as u32, crc);
        assert_eq!(
            activated.is_ok(),
            decode(data).is_ok(),
            "a slot activates exactly the images that decode"
        );
        assert_eq!(slots.active_slot(), activated.ok().map(|_| 1));
    }
}
