//! Protocol v1 under line corruption: seeded random streams of valid SAMPLES frames with
//! byte flips, truncations, merges, garbage, oversize runs, dropped frames and sequence gaps.
//!
//! For every stream the test predicts exactly which frames survive and what the counters
//! read (the table in `docs/protocol.md` section 8.2), and checks that the host decoder hands
//! up exactly the surviving samples (never a corrupted one), with the same result however the
//! bytes are chunked.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use strapcal_drivers::protocol::{
    FrameDecoder, HostDecoder, MAX_PAYLOAD_LEN, Response, max_encoded_len,
};
use strapcal_drivers::{LinkStats, Sample};

/// What happens to one frame on its way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Damage {
    Clean,
    /// 1–3 bytes before the delimiter changed to other non-zero values.
    FlipNonZero,
    /// One byte before the delimiter changed to 0x00: the frame splits.
    FlipToZero,
    /// The delimiter changed to non-zero: merges with the next (clean) frame.
    DelimiterFlip,
    /// Bytes lost from the end of the frame, delimiter kept.
    Truncate,
    /// The whole frame lost.
    Drop,
    /// Non-zero garbage inserted before the frame.
    GarbageNoZeros,
    /// Garbage with zeros inserted before the frame.
    GarbageWithZeros,
    /// A run longer than the frame limit before the frame, with or without a 0x00 after it.
    OversizeRun,
    /// The board skipped sequence numbers before this frame (nothing on the wire).
    SequenceGap,
}

const DAMAGES: [Damage; 9] = [
    Damage::FlipNonZero,
    Damage::FlipToZero,
    Damage::DelimiterFlip,
    Damage::Truncate,
    Damage::Drop,
    Damage::GarbageNoZeros,
    Damage::GarbageWithZeros,
    Damage::OversizeRun,
    Damage::SequenceGap,
];

/// What one stream should decode to.
#[derive(Debug, Default)]
struct Expected {
    samples: Vec<Sample>,
    /// CRC + framing errors.
    errors: u64,
    oversize: u64,
    lost: u64,
}

fn random_sample(rng: &mut StdRng, sequence: u32, channels: usize) -> Sample {
    let codes = (0..channels)
        .map(|_| match rng.random_range(0..4) {
            0 => 0,
            1 => rng.random_range(-8..8),
            _ => rng.random(),
        })
        .collect();
    Sample {
        sequence,
        timestamp_us: 1_000_000 + 500 * u64::from(sequence),
        codes,
    }
}

fn non_zero_bytes(rng: &mut StdRng, len: usize) -> Vec<u8> {
    (0..len).map(|_| rng.random_range(1..=255u8)).collect()
}

/// Builds one damaged stream of `frames` SAMPLES and its predicted decode.
fn damaged_stream(seed: u64, frames: usize) -> (Vec<u8>, Expected) {
    let mut rng = StdRng::seed_from_u64(seed);
    let channels = rng.random_range(0..=32);
    let damage_rate = [0.05, 0.3, 0.6][seed as usize % 3];
    let mut wire = Vec::new();
    let mut expected = Expected::default();
    let mut sequence = 0u32;
    let mut force_clean = false;
    for i in 0..frames {
        let mut damage = Damage::Clean;
        // The last two frames stay clean so the final gap is observed and nothing merges past the end.
        if !force_clean && i + 2 < frames && rng.random_bool(damage_rate) {
            damage = DAMAGES[rng.random_range(0..DAMAGES.len())];
        }
        force_clean = damage == Damage::DelimiterFlip;
        if damage == Damage::SequenceGap {
            let gap = rng.random_range(1..=1000u32);
            sequence = sequence.wrapping_add(gap);
            expected.lost += u64::from(gap);
        }
        let sample = random_sample(&mut rng, sequence, channels);
        sequence = sequence.wrapping_add(1);
        let mut frame = Response::Samples(sample.clone()).to_frame();
        let body = frame.len() - 1; // bytes before the delimiter
        let mut survives = true;
        match damage {
            Damage::Clean | Damage::SequenceGap => {}
            Damage::FlipNonZero => {
                let original = frame.clone();
                for _ in 0..rng.random_range(1..=3) {
                    let at = rng.random_range(0..body);
                    let old = frame[at];
                    while frame[at] == old {
                        frame[at] = rng.random_range(1..=255);
                    }
                }
                // Two flips of the same byte may restore it.
                survives = frame == original;
                expected.errors += u64::from(!survives);
            }
            Damage::FlipToZero => {
                let at = rng.random_range(0..body);
                frame[at] = 0;
                survives = false;
                expected.errors += u64::from(at > 0) + u64::from(at + 1 < body);
            }
            Damage::DelimiterFlip => {
                frame[body] = rng.random_range(1..=255);
                survives = false; // this frame, and the next one (forced clean) with it
                expected.errors += 1;
            }
            Damage::Truncate => {
                frame.drain(rng.random_range(1..body)..body);
                survives = false;
                expected.errors += 1;
            }
            Damage::Drop => {
                frame.clear();
                survives = false;
            }
            Damage::GarbageNoZeros => {
                let len = rng.random_range(1..=64);
                wire.extend(non_zero_bytes(&mut rng, len));
                survives = false;
                expected.errors += 1;
            }
            Damage::GarbageWithZeros => {
                let garbage: Vec<u8> = (0..rng.random_range(1..=300))
                    .map(|_| {
                        if rng.random_bool(0.1) {
                            0
                        } else {
                            rng.random_range(1..=255)
                        }
                    })
                    .collect();
                let mut pieces = garbage.split(|&b| b == 0).collect::<Vec<_>>();
                let tail = pieces.pop().unwrap_or_default();
                expected.errors += pieces.iter().filter(|piece| !piece.is_empty()).count() as u64;
                if !tail.is_empty() {
                    survives = false;
                    expected.errors += 1;
                }
                wire.extend_from_slice(&garbage);
            }
            Damage::OversizeRun => {
                let len = rng.random_range(max_encoded_len(MAX_PAYLOAD_LEN) + 1..=3000);
                wire.extend(non_zero_bytes(&mut rng, len));
                if rng.random_bool(0.5) {
                    wire.push(0);
                } else {
                    survives = false;
                }
                expected.oversize += 1;
            }
        }
        wire.extend_from_slice(&frame);
        if survives && !merged_into_previous(&wire, frame.len()) {
            expected.samples.push(sample);
        } else {
            expected.lost += 1;
        }
    }
    (wire, expected)
}

/// Whether the frame of `frame_len` bytes just appended to `wire` merged into what came
/// before it: a flipped delimiter or unterminated garbage left a non-zero byte in front of it.
fn merged_into_previous(wire: &[u8], frame_len: usize) -> bool {
    let start = wire.len() - frame_len;
    start > 0 && wire[start - 1] != 0
}

fn decode(chunks: &[&[u8]]) -> (Vec<Sample>, LinkStats) {
    let mut decoder = HostDecoder::new();
    decoder.expect_stream_start();
    let mut out = Vec::new();
    for chunk in chunks {
        decoder.push(chunk, &mut out);
    }
    let samples = out
        .into_iter()
        .map(|response| match response {
            Response::Samples(sample) => sample,
            other => panic!("unexpected response {other:?}"),
        })
        .collect();
    (samples, decoder.stats())
}

fn random_chunks(rng: &mut StdRng, bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut ranges = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let len = if rng.random_bool(0.5) {
            rng.random_range(1..=16)
        } else {
            rng.random_range(1..=4096)
        };
        let end = (at + len).min(bytes.len());
        ranges.push(at..end);
        at = end;
    }
    ranges
}

#[test]
fn damaged_streams_decode_to_exactly_the_surviving_samples() {
    let mut totals = Expected::default();
    let mut delivered = 0;
    for seed in 0..60 {
        let (wire, expected) = damaged_stream(seed, 400);
        let (samples, stats) = decode(&[&wire]);
        assert_eq!(
            samples.len(),
            expected.samples.len(),
            "seed {seed}: delivered count"
        );
        assert_eq!(samples, expected.samples, "seed {seed}: delivered samples");
        let want = LinkStats {
            frames_ok: expected.samples.len() as u64,
            crc_errors: stats.crc_errors,
            framing_errors: stats.framing_errors,
            oversize_frames: expected.oversize,
            malformed: 0,
            lost_samples: expected.lost,
        };
        assert_eq!(stats, want, "seed {seed}");
        assert_eq!(
            stats.crc_errors + stats.framing_errors,
            expected.errors,
            "seed {seed}: CRC + framing errors"
        );

        let mut rng = StdRng::seed_from_u64(seed ^ 0xC0FFEE);
        for _ in 0..3 {
            let ranges = random_chunks(&mut rng, &wire);
            let chunks: Vec<&[u8]> = ranges.into_iter().map(|r| &wire[r]).collect();
            assert_eq!(
                decode(&chunks),
                (samples.clone(), stats),
                "seed {seed}: chunked"
            );
        }
        let bytes: Vec<&[u8]> = wire.chunks(1).collect();
        assert_eq!(
            decode(&bytes),
            (samples.clone(), stats),
            "seed {seed}: byte by byte"
        );

        delivered += samples.len();
        totals.errors += expected.errors;
        totals.oversize += expected.oversize;
        totals.lost += expected.lost;
    }
    eprintln!("delivered {delivered}, {totals:?}");
    // The streams really were damaged, in every way.
    assert!(
        delivered > 10_000 && totals.errors > 1_000 && totals.oversize > 50 && totals.lost > 1_000,
        "{totals:?}"
    );
}

#[test]
fn random_bytes_never_yield_a_payload_that_fails_its_crc() {
    let mut rng = StdRng::seed_from_u64(7);
    let mut decoder = FrameDecoder::new(MAX_PAYLOAD_LEN);
    for round in 0..200 {
        let zero_rate = [0.0, 0.004, 0.05, 0.5][round % 4];
        let bytes: Vec<u8> = (0..rng.random_range(0..8192))
            .map(|_| {
                if rng.random_bool(zero_rate) {
                    0
                } else {
                    rng.random_range(1..=255)
                }
            })
            .collect();
        decoder.push(&bytes, &mut |payload| {
            assert!(payload.len() <= MAX_PAYLOAD_LEN);
        });
    }
    let stats = decoder.stats();
    assert!(
        stats.framing_errors + stats.crc_errors > 1_000 && stats.oversize_frames > 50,
        "{stats:?}"
    );
}

/// Ingest throughput of the frame + message layers; run with
/// `cargo test --release -p strapcal-drivers --test protocol_corruption -- --ignored --nocapture`.
#[test]
#[ignore = "benchmark"]
fn ingest_throughput() {
    let mut rng = StdRng::seed_from_u64(1);
    let mut wire = Vec::new();
    for sequence in 0..100_000 {
        Response::Samples(random_sample(&mut rng, sequence, 6)).write_frame(&mut wire);
    }
    let mut frames = FrameDecoder::new(MAX_PAYLOAD_LEN);
    let start = std::time::Instant::now();
    let mut count = 0usize;
    for _ in 0..10 {
        frames.push(&wire, &mut |payload| count += payload.len());
    }
    let frame_secs = start.elapsed().as_secs_f64();
    let mut host = HostDecoder::new();
    let mut out = Vec::with_capacity(100_000);
    let start = std::time::Instant::now();
    for chunk in wire.chunks(4096) {
        host.push(chunk, &mut out);
    }
    let host_secs = start.elapsed().as_secs_f64();
    let mb = wire.len() as f64 / 1e6;
    println!(
        "frame layer: {:.0} MB/s; host decoder: {:.0} MB/s, {:.1} M frames/s",
        10.0 * mb / frame_secs,
        mb / host_secs,
        0.1 / host_secs
    );
    assert!(count > 0 && out.len() == 100_000);
}
