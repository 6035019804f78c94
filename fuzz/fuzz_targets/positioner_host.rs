//! Fuzz target: the positioner protocol, host side (SerialRig). Body: `drivers/tests/fuzz_harness/positioner.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/positioner.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::host(data));
