//! Fuzz body of the frame layer: `FrameDecoder` on arbitrary bytes.
//!
//! Shared by `fuzz/fuzz_targets/frame_decoder.rs` (libFuzzer) and the corpus replay in
//! `drivers/tests/fuzz_replay.rs`. Invariants beyond "no panic": every payload handed up is
//! within the limit and re-encodes to a frame that decodes to the same payload; the counters
//! add up (one counted frame per delimiter at most, `frames_ok` = payloads handed up); the
//! result does not depend on how the bytes are chunked.

use strapcal_drivers::protocol::{FrameDecoder, FrameStats, MAX_PAYLOAD_LEN, encode_frame};

/// Decodes `bytes` pushed in chunks of `chunk` bytes (0: one push).
fn decode(bytes: &[u8], chunk: usize) -> (Vec<Vec<u8>>, FrameStats) {
    let mut decoder = FrameDecoder::default();
    let mut payloads = Vec::new();
    if chunk == 0 {
        decoder.push(bytes, &mut |p| payloads.push(p.to_vec()));
    } else {
        for part in bytes.chunks(chunk) {
            decoder.push(part, &mut |p| payloads.push(p.to_vec()));
        }
    }
    (payloads, decoder.stats())
}

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let (payloads, stats) = decode(bytes, 0);
    assert_eq!(
        stats.frames_ok,
        payloads.len() as u64,
        "frames_ok counts payloads"
    );
    let delimiters = bytes.iter().filter(|&&b| b == 0).count() as u64;
    assert!(
        stats.frames_ok + stats.dropped() <= delimiters,
        "{stats:?} counts more frames than {delimiters} delimiters"
    );
    assert_eq!(
        decode(bytes, usize::from(chunk % 17) + 1),
        (payloads.clone(), stats),
        "chunking changes the result"
    );
    for payload in &payloads {
        assert!(payload.len() <= MAX_PAYLOAD_LEN);
        let mut frame = Vec::new();
        encode_frame(payload, &mut frame);
        let (again, again_stats) = decode(&frame, 0);
        assert_eq!(
            again,
            vec![payload.clone()],
            "re-encoded payload decodes back"
        );
        assert_eq!(again_stats.frames_ok, 1);
    }
}
