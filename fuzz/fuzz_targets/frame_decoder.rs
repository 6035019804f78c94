//! Fuzz target: the frame layer (FrameDecoder). Body: `drivers/tests/fuzz_harness/frame.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/frame.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
