//! Fuzz body of the Allan CSV reader (`cli::allan::analyze_bytes`, what `strapcal allan
//! --input` reads).
//!
//! Shared by `fuzz/fuzz_targets/allan_csv.rs` and `tests/station/fuzz_replay.rs`; a thin
//! call, so it follows the reader when its implementation changes. Input: `[options, csv…]`,
//! the first byte picking the sample rate (low two bits) and whether the file has a header
//! (bit 2). Invariants: every accepted column has at least two samples and finite deviations
//! inside their finite confidence intervals.

use strapcal::cli::allan::{AllanInput, analyze_bytes};

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Some((&options, csv)) = data.split_first() else {
        return;
    };
    let input = AllanInput {
        rate_hz: [1000.0, 1.0, 100.0, 0.25][usize::from(options % 4)],
        column: None,
        unit: "V",
        no_header: options & 4 != 0,
    };
    let Ok(columns) = analyze_bytes(csv, &input) else {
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
