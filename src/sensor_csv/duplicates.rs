//! Duplicated data in a sensor CSV: a segment copied under a new id, a block of rows pasted
//! twice, every row doubled. Duplicates are not new measurements; averaged as if they were,
//! they shrink the segment means' uncertainties and the fit's.
//!
//! A single repeated sample proves nothing: the ADC quantizes, and within one segment of
//! the simulated block each channel takes only some tens of distinct values, so two samples
//! may agree in all six readings by chance. Two *consecutive* rows repeated elsewhere
//! (probability of the order of the single-row one squared) and many rows equal to the row
//! before them are not chance. So the reader refuses
//!
//! * a pair of consecutive rows of a segment that appears again (in any segment), and
//! * a segment in which at least [`MIN_REPEATS`] rows and more than 1 % of its rows equal
//!   the row before them.

use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};

use super::{CsvError, SegmentRecording};

/// Fewest rows equal to their predecessor that make a segment "rows doubled".
pub const MIN_REPEATS: usize = 3;

fn same(a: &[f64; 6], b: &[f64; 6]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn pair_hash(a: &[f64; 6], b: &[f64; 6]) -> u64 {
    let mut h = DefaultHasher::new();
    for v in a.iter().chain(b) {
        v.to_bits().hash(&mut h);
    }
    h.finish()
}

/// Checks `segments` (rows on the 1-based lines `lines[segment][row]`).
pub(super) fn check(segments: &[SegmentRecording], lines: &[Vec<usize>]) -> Result<(), CsvError> {
    for (segment, rows) in segments.iter().zip(lines) {
        let s = &segment.samples;
        let repeats: Vec<usize> = (1..s.len()).filter(|&k| same(&s[k], &s[k - 1])).collect();
        if repeats.len() >= MIN_REPEATS && repeats.len() * 100 > s.len() {
            let k = repeats[0];
            return Err(CsvError::at(
                rows[k],
                None,
                format!(
                    "segment {}: {} of its {} rows repeat the row before them (first: line {} \
                     repeats line {}): duplicated rows?",
                    segment.spec.id,
                    repeats.len(),
                    s.len(),
                    rows[k],
                    rows[k - 1]
                ),
            ));
        }
    }
    let mut seen: HashMap<u64, (usize, usize)> = HashMap::new();
    for (i, segment) in segments.iter().enumerate() {
        let s = &segment.samples;
        for k in 0..s.len().saturating_sub(1) {
            let key = pair_hash(&s[k], &s[k + 1]);
            match seen.get(&key) {
                Some(&(i0, k0))
                    if same(&segments[i0].samples[k0], &s[k])
                        && same(&segments[i0].samples[k0 + 1], &s[k + 1]) =>
                {
                    let first = &segments[i0];
                    let cause = if i0 == i {
                        "duplicated rows?".to_owned()
                    } else {
                        format!("segment {} copied under a new id?", first.spec.id)
                    };
                    return Err(CsvError::at(
                        lines[i][k],
                        None,
                        format!(
                            "segment {}: lines {}–{} repeat lines {}–{} (segment {}) reading \
                             for reading: {cause}",
                            segment.spec.id,
                            lines[i][k],
                            lines[i][k + 1],
                            lines[i0][k0],
                            lines[i0][k0 + 1],
                            first.spec.id
                        ),
                    ));
                }
                Some(_) => {}
                None => {
                    seen.insert(key, (i, k));
                }
            }
        }
    }
    Ok(())
}
