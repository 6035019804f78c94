//! Fuzz body of the station configuration (`Config::parse`, docs/configuration.md).
//!
//! Shared by `fuzz/fuzz_targets/station_toml.rs` and `tests/station/fuzz_replay.rs`.
//! Invariant: an accepted configuration's normalized TOML (what is stored with every run)
//! is itself accepted and normalizes to the same text.

use strapcal::config::Config;

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(config) = Config::parse(text) else {
        return;
    };
    let again = Config::parse(&config.toml)
        .unwrap_or_else(|e| panic!("normalized {:?} is refused: {e:#}", config.toml));
    assert_eq!(again.toml, config.toml, "normalization is not stable");
    assert_eq!(again.boards.len(), config.boards.len());
}
