//! Fuzz target: the HTTP extractors and routing (router + oneshot). Body: `tests/station/fuzz_harness/http_extract.rs` (replayed by `cargo test`).
//! Needs `--features station`.
#![no_main]

#[path = "../../tests/station/fuzz_harness/http_extract.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
