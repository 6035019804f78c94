//! Fuzz target: the sensor-segment CSV reader (sensor_csv::read_segments). Body: `tests/station/fuzz_harness/sensor_csv.rs` (replayed by `cargo test`).
//! Needs `--features station`.
#![no_main]

#[path = "../../tests/station/fuzz_harness/sensor_csv.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::run(data));
