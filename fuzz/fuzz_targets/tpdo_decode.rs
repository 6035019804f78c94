//! Fuzz target: the TPDO decoder (TpdoAssembler). Body: `drivers/tests/fuzz_harness/tpdo.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/tpdo.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
