//! The bodies of the driver-side fuzz targets (`fuzz/fuzz_targets/`), one file per parser.
//!
//! Each file is compiled twice: into its libFuzzer target (`#[path]` include, nightly,
//! `cargo fuzz run`) and into `drivers/tests/fuzz_replay.rs` (stable `cargo test`), which
//! replays the committed corpus `fuzz/corpus/<target>/` through the same function.

pub mod block_toml;
pub mod device_decoder;
pub mod frame;
pub mod host_decoder;
pub mod nvm_image;
pub mod positioner;
pub mod sdo;
pub mod slcan;
pub mod tpdo;
pub mod wire;
