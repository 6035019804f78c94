//! Fuzz target: the positioner protocol, device side (SimPositioner, serve_lines). Body: `drivers/tests/fuzz_harness/positioner.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/positioner.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::device(data));
