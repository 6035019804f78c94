//! Part 3: SAMPLES frames with random byte corruption through the host decoder.
//!
//! The board side: frame `n` carries sequence `n` (mod 2³²), timestamp `n` ms and 8 codes
//! drawn from a keyed hash of `(n, channel)` (24-bit, sign-extended, like the block's ADC),
//! so any accepted sample can be checked against what was sent. The line: every byte,
//! delimiters included, independently with probability `p` is replaced by a different value
//! (XOR with a uniform non-zero byte) — a byte-level substitution model: it splits frames (a
//! byte turned 0x00), merges them (a delimiter turned non-zero) and damages payload, CRC and
//! COBS code bytes alike; it neither inserts nor deletes bytes. The host side:
//! `HostDecoder` (`FrameDecoder` inside), fed in random-size chunks, told the ADC resolution
//! and the sample width as `StreamBoard` tells it after IDENTITY and CONFIGURE (or bare, with
//! `--bare-decoder`: CRC and message layout only).
//!
//! Counted: frames sent and damaged, responses accepted (clean, corrupted, other types), the
//! decoder's rejections by kind, and for every corrupted sample accepted whether the
//! station's acquisition would average it in (right code count, codes inside the 24-bit
//! limits) and whether a timestamp-against-sequence check would catch it. Expected residual: a damaged frame that reaches the CRC check passes
//! CRC-16 with probability about 2⁻¹⁶ when its error pattern is effectively random (a
//! single damaged payload byte is a burst ≤ 16 bits and always caught).

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use strapcal_drivers::Sample;
use strapcal_drivers::protocol::{HostDecoder, Response};

use super::{PartReport, item_seed, splitmix64};

/// Options of the corruption part.
#[derive(Debug, Clone)]
pub struct CorruptionOptions {
    /// SAMPLES frames sent.
    pub frames: u64,
    /// Probability that a byte is replaced.
    pub byte_error_rate: f64,
    /// Decode as a bare `HostDecoder` (CRC and layout only), not as the station's serial
    /// board does after IDENTITY and CONFIGURE (which also refuses SAMPLES of the wrong
    /// width or with codes outside the 24-bit ADC range).
    pub bare_decoder: bool,
    /// Seed of the codes' key and of the damage.
    pub seed: u64,
}

/// Channels per SAMPLES frame (the simulated block's eight).
const CHANNELS: u64 = 8;
/// Sample period, µs (1000 Hz).
const PERIOD_US: u64 = 1000;
/// Frames generated, damaged and decoded at a time (memory stays constant).
const BATCH: u64 = 4096;

/// What frame `n` carries.
fn sent(key: u64, n: u64) -> Sample {
    let codes = (0..CHANNELS)
        .map(|c| {
            let h = splitmix64(key ^ n.wrapping_mul(CHANNELS).wrapping_add(c));
            // 24 bits, sign-extended into an i32: the block's ADC codes.
            ((h as u32) << 8) as i32 >> 8
        })
        .collect();
    Sample {
        sequence: n as u32,
        timestamp_us: n * PERIOD_US,
        codes,
    }
}

/// Counters of the part.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Counts {
    /// Frames sent.
    pub frames: u64,
    /// Frames with at least one replaced byte (delimiter included).
    pub damaged_frames: u64,
    /// Bytes on the line.
    pub bytes: u64,
    /// Bytes replaced.
    pub replaced_bytes: u64,
    /// SAMPLES accepted identical to a frame sent.
    pub accepted_clean: u64,
    /// SAMPLES accepted whose content differs from what was sent under their sequence.
    pub accepted_corrupted: u64,
    /// Of those, how many the station's acquisition would average in silently (8 codes,
    /// none at or beyond the 24-bit limits, which acquisition counts as saturated).
    pub corrupted_reaching_averages: u64,
    /// Of those, how many a timestamp check (timestamp = sequence · period) would catch.
    pub corrupted_caught_by_timestamp: u64,
    /// Frames with two or more replaced bytes (their error pattern is effectively random
    /// for the CRC; a single replaced payload byte is always caught).
    pub multi_byte_damaged_frames: u64,
    /// The first few corrupted samples accepted: what arrived and what was sent under
    /// that sequence number.
    pub corrupted_examples: Vec<String>,
    /// Other response types decoded from the damaged SAMPLES stream.
    pub accepted_other: u64,
    /// Decoder rejections: CRC mismatch.
    pub crc_errors: u64,
    /// Decoder rejections: invalid COBS or too short.
    pub framing_errors: u64,
    /// Decoder rejections: over the frame limit.
    pub oversize: u64,
    /// Decoder rejections: passed CRC, not a valid message.
    pub malformed: u64,
    /// Sequence gaps counted as lost samples.
    pub lost_samples: u64,
}

/// Whether `src/station/acquire.rs` would take `sample` into the averages: the enabled
/// channel count, and every code strictly inside the 24-bit limits (at or beyond them a code
/// counts as saturated and the run fails).
fn reaches_averages(sample: &Sample) -> bool {
    const CODE_MAX: i32 = (1 << 23) - 1;
    sample.codes.len() == CHANNELS as usize
        && sample.codes.iter().all(|&c| -CODE_MAX < c && c < CODE_MAX)
}

/// Whether the timestamp is the one the sequence number implies (a proposed extra check).
fn timestamp_matches(sample: &Sample) -> bool {
    sample.timestamp_us == u64::from(sample.sequence) * PERIOD_US
}

/// An accepted corrupted sample next to what was sent under its sequence number.
fn describe(got: &Sample, sent: &Sample, frames: u64) -> String {
    let sent = if u64::from(got.sequence) < frames {
        format!(
            "{:?} @{} µs {:?}",
            sent.sequence, sent.timestamp_us, sent.codes
        )
    } else {
        "nothing (sequence never sent)".to_owned()
    };
    format!(
        "got seq {} @{} µs {:?}, sent {sent}",
        got.sequence, got.timestamp_us, got.codes
    )
}

/// Sends `options.frames` frames through the damaging line into a `HostDecoder`.
pub fn measure(options: &CorruptionOptions) -> Counts {
    let key = item_seed(options.seed, 3, 0);
    let mut rng = StdRng::seed_from_u64(item_seed(options.seed, 3, 1));
    let p = options.byte_error_rate.clamp(0.0, 1.0);
    // Bytes until the next replaced one: geometric, from the inverse CDF.
    let ln_q = (1.0 - p).ln();
    let gap = |rng: &mut StdRng| -> u64 {
        if p <= 0.0 {
            return u64::MAX;
        }
        if p >= 1.0 {
            return 0;
        }
        let u: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
        (u.ln() / ln_q).floor().min(u64::MAX as f64 / 2.0) as u64
    };
    let mut next_damage = gap(&mut rng);
    let mut decoder = HostDecoder::new();
    if !options.bare_decoder {
        // What `StreamBoard` tells its decoder from IDENTITY and CONFIGURE.
        decoder.expect_adc_bits(24);
        decoder.expect_sample_width(CHANNELS as usize);
    }
    let mut counts = Counts::default();
    let mut wire = Vec::new();
    let mut out = Vec::new();
    let mut n = 0u64;
    while n < options.frames {
        wire.clear();
        let end = (n + BATCH).min(options.frames);
        for k in n..end {
            let start = wire.len();
            Response::Samples(sent(key, k)).write_frame(&mut wire);
            let mut damaged = 0u64;
            let len = (wire.len() - start) as u64;
            let mut at = 0u64;
            while next_damage < len - at {
                at += next_damage;
                let i = start + at as usize;
                wire[i] ^= rng.random_range(1..=255u8);
                counts.replaced_bytes += 1;
                damaged += 1;
                at += 1;
                next_damage = gap(&mut rng);
            }
            next_damage -= len - at;
            counts.damaged_frames += u64::from(damaged > 0);
            counts.multi_byte_damaged_frames += u64::from(damaged > 1);
        }
        counts.bytes += wire.len() as u64;
        let mut rest = &wire[..];
        while !rest.is_empty() {
            let take = rng.random_range(1..=4096usize).min(rest.len());
            decoder.push(&rest[..take], &mut out);
            rest = &rest[take..];
        }
        for response in out.drain(..) {
            match response {
                Response::Samples(sample) => {
                    let n = u64::from(sample.sequence);
                    if n < options.frames && sample == sent(key, n) {
                        counts.accepted_clean += 1;
                    } else {
                        counts.accepted_corrupted += 1;
                        counts.corrupted_reaching_averages += u64::from(reaches_averages(&sample));
                        counts.corrupted_caught_by_timestamp +=
                            u64::from(!timestamp_matches(&sample));
                        if counts.corrupted_examples.len() < 5 {
                            counts.corrupted_examples.push(describe(
                                &sample,
                                &sent(key, n),
                                options.frames,
                            ));
                        }
                    }
                }
                _ => counts.accepted_other += 1,
            }
        }
        n = end;
    }
    counts.frames = options.frames;
    let stats = decoder.stats();
    counts.crc_errors = stats.crc_errors;
    counts.framing_errors = stats.framing_errors;
    counts.oversize = stats.oversize_frames;
    counts.malformed = stats.malformed;
    counts.lost_samples = stats.lost_samples;
    counts
}

/// Runs the part.
pub fn run(options: &CorruptionOptions) -> anyhow::Result<PartReport> {
    anyhow::ensure!(
        (0.0..=1.0).contains(&options.byte_error_rate),
        "--byte-error-rate {} must be a probability",
        options.byte_error_rate
    );
    let c = measure(options);
    let mut report = PartReport::new(format!(
        "corruption: {} SAMPLES frames, byte error rate {}, seed {}",
        options.frames, options.byte_error_rate, options.seed
    ));
    report.figure(
        "line",
        format!(
            "{} bytes, {} replaced ({:.4} %), {} frames damaged ({:.2} %)",
            c.bytes,
            c.replaced_bytes,
            100.0 * c.replaced_bytes as f64 / c.bytes.max(1) as f64,
            c.damaged_frames,
            100.0 * c.damaged_frames as f64 / c.frames.max(1) as f64
        ),
    );
    report.figure(
        "accepted",
        format!(
            "{} clean samples, {} corrupted samples, {} other responses",
            c.accepted_clean, c.accepted_corrupted, c.accepted_other
        ),
    );
    report.figure(
        "rejected",
        format!(
            "crc {}, framing {}, oversize {}, malformed {}; lost samples counted {}",
            c.crc_errors, c.framing_errors, c.oversize, c.malformed, c.lost_samples
        ),
    );
    // Damaged frames that reached the CRC check: those rejected by it plus those that passed.
    let checked = c.crc_errors + c.malformed + c.accepted_corrupted + c.accepted_other;
    report.figure(
        "expected CRC-16 escapes",
        format!(
            "≈ {:.2} ({} frames with ≥ 2 replaced bytes × 2⁻¹⁶); at most ≈ {:.2} ({checked} \
             damaged payloads checked × 2⁻¹⁶)",
            c.multi_byte_damaged_frames as f64 / 65536.0,
            c.multi_byte_damaged_frames,
            checked as f64 / 65536.0
        ),
    );
    report.figure(
        "corrupted samples acquisition would average in",
        format!(
            "{} of {} (the others: wrong code count or a code at the 24-bit limits → the run \
             fails, as saturated); a timestamp = sequence · 1 ms check catches {}",
            c.corrupted_reaching_averages, c.accepted_corrupted, c.corrupted_caught_by_timestamp
        ),
    );
    for (i, example) in c.corrupted_examples.iter().enumerate() {
        report.figure(format!("corrupted sample {}", i + 1), example);
    }
    report.check(
        "corrupted samples accepted",
        c.accepted_corrupted == 0,
        c.accepted_corrupted.to_string(),
    );
    report.check(
        "other responses decoded from a SAMPLES stream",
        c.accepted_other == 0,
        c.accepted_other.to_string(),
    );
    report.check(
        "clean frames accepted (undamaged frames, minus those lost to a damaged neighbour)",
        c.accepted_clean <= c.frames - c.damaged_frames && c.accepted_clean > 0,
        format!(
            "{} of {} undamaged",
            c.accepted_clean,
            c.frames - c.damaged_frames
        ),
    );
    Ok(report)
}
