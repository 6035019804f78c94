//! Fuzz body of the station's stream decoder: `HostDecoder` on arbitrary board bytes.
//!
//! Shared by `fuzz/fuzz_targets/host_decoder.rs` and `drivers/tests/fuzz_replay.rs`.
//! Invariants: every good frame is one response or one malformed count; a decoded response
//! re-encodes to the very payload it came from (the decoder is strict: nothing is silently
//! normalized), validates, and its frame decodes back to it; lost samples only come from
//! SAMPLES gaps; chunking does not change the result.

use strapcal_drivers::protocol::{FrameDecoder, HostDecoder, Response};

/// Runs one input; panics on a broken invariant. The first byte picks the chunk size and
/// whether a stream start is announced; the rest is the byte stream.
pub fn run(data: &[u8]) {
    let Some((&control, bytes)) = data.split_first() else {
        return;
    };
    let start = control & 0x80 != 0;
    let chunk = usize::from(control & 0x1F) + 1;

    let mut decoder = HostDecoder::new();
    if start {
        decoder.expect_stream_start();
    }
    let mut responses = Vec::new();
    decoder.push(bytes, &mut responses);
    let stats = decoder.stats();
    assert_eq!(
        stats.frames_ok,
        responses.len() as u64 + stats.malformed,
        "every good frame is a response or a malformed count: {stats:?}"
    );
    assert_eq!(stats.malformed > 0, decoder.last_error().is_some());
    let samples = responses
        .iter()
        .filter(|r| matches!(r, Response::Samples(_)))
        .count();
    if samples == 0 {
        assert_eq!(stats.lost_samples, 0, "lost samples without any SAMPLES");
    }

    // The payloads the frame layer handed up, in order, to compare with the responses.
    let mut payloads = Vec::new();
    FrameDecoder::default().push(bytes, &mut |p| payloads.push(p.to_vec()));
    let mut decoded = payloads
        .iter()
        .filter_map(|p| Response::decode(p).ok().map(|r| (p, r)));
    for response in &responses {
        let (payload, same) = decoded.next().expect("a payload per response");
        assert_eq!(&same, response, "HostDecoder and Response::decode agree");
        let mut again = Vec::new();
        response.encode(&mut again);
        assert_eq!(&again, payload, "decode → encode gives the payload back");
        assert!(response.validate().is_ok(), "a decoded response validates");
    }
    assert!(decoded.next().is_none());

    let mut chunked = HostDecoder::new();
    if start {
        chunked.expect_stream_start();
    }
    let mut chunked_responses = Vec::new();
    for part in bytes.chunks(chunk) {
        chunked.push(part, &mut chunked_responses);
    }
    assert_eq!(chunked.stats(), stats, "chunking changes the counters");
    assert_eq!(
        chunked_responses, responses,
        "chunking changes the responses"
    );
}
