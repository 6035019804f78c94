//! Fuzz target: the station's stream decoder (HostDecoder). Body: `drivers/tests/fuzz_harness/host_decoder.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/host_decoder.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
