//! The bodies of the station-side fuzz targets (`fuzz/fuzz_targets/`), one file per parser.
//!
//! Each file is compiled twice: into its libFuzzer target (`#[path]` include, nightly,
//! `cargo fuzz run`) and into `fuzz_replay` of this test binary (stable `cargo test`), which
//! replays the committed corpus `fuzz/corpus/<target>/` through the same function.

pub mod allan_csv;
pub mod http_extract;
pub mod sensor_csv;
pub mod station_toml;
