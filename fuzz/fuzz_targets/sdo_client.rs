//! Fuzz target: the SDO client (SdoTransfer) on arbitrary responses. Body: `drivers/tests/fuzz_harness/sdo.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/sdo.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::client(data));
