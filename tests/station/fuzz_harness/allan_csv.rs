//! Fuzz body of the Allan CSV reader (`allan_cli::analyze_csv`, `strapcal allan --input`).
//!
//! Shared by `fuzz/fuzz_targets/allan_csv.rs` and `tests/station/fuzz_replay.rs`; a thin
//! call, so it follows the reader when its implementation changes. `analyze_csv` reads a
//! path, so each input goes through a scratch file (one per process). Input: `[rate, csv…]`,
//! the first byte picking the sample rate. Invariants: every accepted column has at least
//! two samples and finite deviations inside their finite confidence intervals.

use std::path::PathBuf;
use std::sync::OnceLock;

use strapcal::allan_cli::analyze_csv;

fn scratch() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        std::env::temp_dir().join(format!("strapcal-fuzz-allan-{}.csv", std::process::id()))
    })
}

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Some((&rate, csv)) = data.split_first() else {
        return;
    };
    let rate_hz = [1000.0, 1.0, 100.0, 0.25][usize::from(rate % 4)];
    std::fs::write(scratch(), csv).expect("scratch file");
    let Ok(columns) = analyze_csv(scratch(), rate_hz, None, "V") else {
        return;
    };
    for column in &columns {
        assert!(column.noise.samples >= 2);
        for point in column
            .noise
            .allan
            .points
            .iter()
            .chain(&column.noise.hadamard.points)
        {
            assert!(
                point.dev.is_finite()
                    && point.dev >= 0.0
                    && point.ci_low.is_finite()
                    && point.ci_high.is_finite()
                    && point.ci_low <= point.dev
                    && point.dev <= point.ci_high,
                "column {:?}: {point:?}",
                column.column
            );
        }
    }
}
