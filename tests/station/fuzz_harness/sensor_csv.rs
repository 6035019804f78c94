//! Fuzz body of the sensor-segment CSV reader (`sensor_csv::read_segments`,
//! docs/sensor-csv.md).
//!
//! Shared by `fuzz/fuzz_targets/sensor_csv.rs` and `tests/station/fuzz_replay.rs`; a thin
//! call, so it follows the reader when its implementation changes. Invariants: an accepted
//! file has finite samples and unit, orthogonal directions; written back with
//! `write_segments` it reads back to the same metadata, segments, samples and temperatures.

use strapcal::sensor_csv::{read_segments, write_segments};

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Ok(csv) = read_segments(data) else {
        return;
    };
    for segment in &csv.segments {
        assert!(
            segment.samples.len() >= 2,
            "segment {} too short",
            segment.spec.id
        );
        assert!(segment.samples.iter().flatten().all(|v| v.is_finite()));
        let (down, north) = (segment.spec.down_block(), segment.spec.north_block());
        assert!((down.norm() - 1.0).abs() < 1e-6 && (north.norm() - 1.0).abs() < 1e-6);
        assert!(down.dot(&north).abs() < 1e-6);
        assert!(
            segment
                .spec
                .table_rate_block_rad_per_s
                .iter()
                .all(|v| v.is_finite())
        );
    }
    let mut written = Vec::new();
    write_segments(&mut written, &csv.metadata, &csv.segments).expect("write to memory");
    let again = read_segments(written.as_slice()).unwrap_or_else(|e| {
        panic!(
            "written CSV is refused: {e}\n{}",
            String::from_utf8_lossy(&written)
        )
    });
    assert_eq!(again.metadata, csv.metadata, "metadata round trip");
    assert_eq!(again.segments.len(), csv.segments.len());
    for (a, b) in again.segments.iter().zip(&csv.segments) {
        assert_eq!((a.spec.id, a.spec.use_), (b.spec.id, b.spec.use_));
        assert_eq!(a.samples, b.samples, "samples round trip");
        assert_eq!(
            a.temperature_v.len(),
            b.temperature_v.len(),
            "temperatures round trip"
        );
        let bits = |t: &[[f64; 2]]| t.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.temperature_v), bits(&b.temperature_v));
        assert!((a.spec.down_block() - b.spec.down_block()).norm() < 1e-9);
        assert!((a.spec.north_block() - b.spec.north_block()).norm() < 1e-9);
        assert_eq!(
            a.spec.table_rate_block_rad_per_s,
            b.spec.table_rate_block_rad_per_s
        );
    }
}
