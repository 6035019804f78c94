//! Fuzz target: the slcan line codec (SlcanDecoder, SlcanLine). Body: `drivers/tests/fuzz_harness/slcan.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/slcan.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
