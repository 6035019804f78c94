//! Fuzz target: the station configuration (Config::parse). Body: `tests/station/fuzz_harness/station_toml.rs` (replayed by `cargo test`).
//! Needs `--features station`.
#![no_main]

#[path = "../../tests/station/fuzz_harness/station_toml.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
