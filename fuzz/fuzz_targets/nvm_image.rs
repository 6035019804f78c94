//! Fuzz target: the NVM image reader, compensation and slots. Body: `drivers/tests/fuzz_harness/nvm_image.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/nvm_image.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
