//! Fuzz body of the slcan (Lawicel) codec: `SlcanDecoder` on arbitrary bytes, either
//! direction (the host reads an adapter, the simulated adapter reads a host).
//!
//! Shared by `fuzz/fuzz_targets/slcan_codec.rs` and `drivers/tests/fuzz_replay.rs`.
//! Invariants: `malformed()` counts exactly the lines that failed; every parsed line
//! re-encodes to bytes that decode to the same line; chunking does not change the result.

use strapcal_drivers::can::slcan::SlcanDecoder;

/// Runs one input; panics on a broken invariant. The first byte picks the chunk size.
pub fn run(data: &[u8]) {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let mut decoder = SlcanDecoder::new();
    let mut lines = Vec::new();
    decoder.push(bytes, &mut lines);
    let failed = lines.iter().filter(|l| l.is_err()).count() as u64;
    assert_eq!(
        decoder.malformed(),
        failed,
        "malformed counts the failed lines"
    );

    for line in lines.iter().flatten() {
        let mut wire = Vec::new();
        line.encode(&mut wire);
        let mut again = Vec::new();
        SlcanDecoder::new().push(&wire, &mut again);
        assert_eq!(again, vec![Ok(*line)], "{line} re-encodes to {wire:?}");
    }

    let mut chunked = SlcanDecoder::new();
    let mut chunked_lines = Vec::new();
    for part in bytes.chunks(usize::from(chunk % 40) + 1) {
        chunked.push(part, &mut chunked_lines);
    }
    assert_eq!(chunked_lines, lines, "chunking changes the lines");
    assert_eq!(chunked.malformed(), decoder.malformed());
}
