//! Fuzz target: the simulated block description (BlockSpec::from_toml). Body: `drivers/tests/fuzz_harness/block_toml.rs` (replayed by `cargo test`).
#![no_main]

#[path = "../../drivers/tests/fuzz_harness/wire.rs"]
mod wire;

#[path = "../../drivers/tests/fuzz_harness/block_toml.rs"]
#[allow(dead_code)]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
