//! Fuzz target: the Allan CSV reader (cli::allan::analyze_csv). Body: `tests/station/fuzz_harness/allan_csv.rs` (replayed by `cargo test`).
//! Needs `--features station`.
#![no_main]

#[path = "../../tests/station/fuzz_harness/allan_csv.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
