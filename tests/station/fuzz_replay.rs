//! Replays the committed fuzz corpora of the station parsers (`fuzz/corpus/<target>/`)
//! through the same bodies the libFuzzer targets run (`fuzz_harness/`), on stable.
//!
//! Every corpus directory must exist and hold at least one input, so a missing or emptied
//! corpus fails here instead of passing silently. See docs/reliability.md.

#[path = "fuzz_harness/mod.rs"]
mod fuzz_harness;

use fuzz_harness::{allan_csv, http_extract, sensor_csv, station_toml};

#[path = "../../fuzz/replay.rs"]
mod replay;

/// Replays `fuzz/corpus/<target>/` through `body`.
fn replay(target: &str, body: fn(&[u8])) {
    replay::replay(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")),
        target,
        body,
    );
}

#[test]
fn station_toml_corpus() {
    replay("station_toml", station_toml::run);
}

#[test]
fn sensor_csv_corpus() {
    replay("sensor_csv", sensor_csv::run);
}

#[test]
fn allan_csv_corpus() {
    replay("allan_csv", allan_csv::run);
}

#[test]
fn http_extract_corpus() {
    replay("http_extract", http_extract::run);
}
