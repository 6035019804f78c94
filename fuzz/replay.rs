//! Corpus replay for the stable `cargo test` side of the fuzz targets: runs a target's
//! body on every committed input of `fuzz/corpus/<target>/`.
//!
//! Included (`#[path]`) by `drivers/tests/fuzz_replay.rs` and
//! `tests/station/fuzz_replay.rs`. A missing or empty corpus directory fails, so the replay
//! cannot pass silently.

use std::path::{Path, PathBuf};

/// Runs `body` on every file of `fuzz/corpus/<target>/` under `repo_root`; panics naming
/// the first input that fails, or the directory if it is missing or empty.
pub fn replay(repo_root: &Path, target: &str, body: fn(&[u8])) {
    let dir = repo_root.join("fuzz/corpus").join(target);
    let entries = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("fuzz corpus {} is missing: {e}", dir.display()));
    let mut files: Vec<PathBuf> = entries
        .map(|entry| entry.expect("corpus entry").path())
        .filter(|path| path.is_file())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "fuzz corpus {} is empty", dir.display());
    for path in &files {
        let data = std::fs::read(path).expect("corpus file");
        let outcome = std::panic::catch_unwind(|| body(&data));
        assert!(
            outcome.is_ok(),
            "{target}: corpus input {} fails",
            path.display()
        );
    }
}
