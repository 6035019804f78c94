//! Fuzz target: the simulated firmware's request decoder (DeviceDecoder + SimDevice). Body: `drivers/tests/fuzz_harness/device_decoder.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/wire.rs"]
mod wire;

#[path = "../../drivers/tests/fuzz_harness/device_decoder.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
