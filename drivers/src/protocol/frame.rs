//! Frame layer: `COBS(payload ‖ crc16_le) ‖ 0x00`.
//!
//! The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) of the
//! payload, appended little-endian; the payload and CRC are COBS-encoded together and the
//! frame ends with a single 0x00 delimiter. [`FrameDecoder`] is the receive side: it never
//! allocates after construction, never hands up a payload whose CRC does not match, and
//! resynchronizes on the next 0x00 after any bad frame.

use crc::{CRC_16_IBM_3740, Crc, Table};

/// Largest payload (message type + body) accepted, in bytes.
pub const MAX_PAYLOAD_LEN: usize = 1024;

/// Length of the CRC trailer inside a frame, in bytes.
pub const CRC_LEN: usize = 2;

/// CRC-16/CCITT-FALSE (the catalogue's CRC-16/IBM-3740), slice-by-16 tables.
static CRC16: Crc<u16, Table<16>> = Crc::<u16, Table<16>>::new(&CRC_16_IBM_3740);

/// CRC-16/CCITT-FALSE of `bytes` (check value: `crc16(b"123456789") == 0x29B1`).
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// Longest encoded frame (without the 0x00 delimiter) that can carry `max_payload_len` bytes.
pub const fn max_encoded_len(max_payload_len: usize) -> usize {
    cobs::max_encoding_length(max_payload_len + CRC_LEN)
}

/// Counters of the frame layer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Frames with valid COBS and CRC.
    pub frames_ok: u64,
    /// Frames with valid COBS whose CRC did not match.
    pub crc_errors: u64,
    /// Frames with invalid COBS, or too short to hold a CRC (empty frames between two 0x00 are ignored, not counted).
    pub framing_errors: u64,
    /// Frames longer than the maximum, dropped up to the next 0x00.
    pub oversize_frames: u64,
}

impl FrameStats {
    /// Frames dropped for any reason (CRC, framing, oversize).
    pub fn dropped(&self) -> u64 {
        self.crc_errors + self.framing_errors + self.oversize_frames
    }
}

/// Appends the wire form of `payload` to `out`: `COBS(payload ‖ crc16_le(payload)) ‖ 0x00`.
///
/// Payloads longer than [`MAX_PAYLOAD_LEN`] are encoded too, but a receiver with the default
/// limit drops them as oversize.
pub fn encode_frame(payload: &[u8], out: &mut Vec<u8>) {
    let crc = crc16(payload).to_le_bytes();
    let start = out.len();
    out.resize(
        start + cobs::max_encoding_length(payload.len() + CRC_LEN),
        0,
    );
    let mut encoder = cobs::CobsEncoder::new(&mut out[start..]);
    // The destination is sized with `cobs::max_encoding_length`, so neither push can fail.
    let pushed = encoder.push(payload).and_then(|()| encoder.push(&crc));
    if pushed.is_err() {
        out.truncate(start);
        return;
    }
    let len = encoder.finalize();
    out.truncate(start + len);
    out.push(0);
}

/// Incremental frame decoder; resynchronizes on the next 0x00 after any bad frame.
///
/// Bytes are accumulated until a 0x00 delimiter, then the frame is COBS-decoded in place and
/// its CRC checked. Consecutive delimiters (empty frames) are ignored and not counted. A frame
/// whose encoded length exceeds [`max_encoded_len`]`(max_payload_len)`, or whose decoded
/// payload exceeds `max_payload_len`, is dropped and counted in
/// [`FrameStats::oversize_frames`]; accumulation stops as soon as the limit is passed, so
/// memory stays bounded whatever the input.
#[derive(Debug)]
pub struct FrameDecoder {
    /// Encoded bytes of the frame being received (capacity fixed at construction).
    buf: Vec<u8>,
    /// Largest accepted payload.
    max_payload_len: usize,
    /// Largest accepted encoded frame, without the delimiter.
    max_encoded_len: usize,
    /// The current frame passed the limit; skip to the next 0x00.
    overflowed: bool,
    stats: FrameStats,
}

impl FrameDecoder {
    /// A decoder accepting payloads up to `max_payload_len` bytes.
    pub fn new(max_payload_len: usize) -> Self {
        let max_encoded_len = max_encoded_len(max_payload_len);
        Self {
            buf: Vec::with_capacity(max_encoded_len),
            max_payload_len,
            max_encoded_len,
            overflowed: false,
            stats: FrameStats::default(),
        }
    }

    /// Feeds bytes; calls `on_payload` with each good payload (type + body, CRC stripped).
    ///
    /// Bytes may arrive in any chunking; the result is the same as for one push of the
    /// concatenation.
    pub fn push(&mut self, bytes: &[u8], on_payload: &mut dyn FnMut(&[u8])) {
        let mut rest = bytes;
        while !rest.is_empty() {
            match rest.iter().position(|&b| b == 0) {
                Some(end) => {
                    self.accumulate(&rest[..end]);
                    self.end_frame(on_payload);
                    rest = &rest[end + 1..];
                }
                None => {
                    self.accumulate(rest);
                    rest = &[];
                }
            }
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Whether the decoder is between frames (the last byte seen was a delimiter, or none yet).
    pub fn is_idle(&self) -> bool {
        self.buf.is_empty() && !self.overflowed
    }

    /// Appends non-zero bytes of the current frame, switching to skip mode past the limit.
    fn accumulate(&mut self, part: &[u8]) {
        if self.overflowed || part.is_empty() {
            return;
        }
        if self.buf.len() + part.len() > self.max_encoded_len {
            self.overflowed = true;
            self.buf.clear();
        } else {
            self.buf.extend_from_slice(part);
        }
    }

    /// Handles a delimiter: decodes, checks and hands up the accumulated frame.
    fn end_frame(&mut self, on_payload: &mut dyn FnMut(&[u8])) {
        if self.overflowed {
            self.overflowed = false;
            self.stats.oversize_frames += 1;
            return;
        }
        if self.buf.is_empty() {
            return;
        }
        match cobs::decode_in_place_report(&mut self.buf) {
            Ok(report) if report.frame_size() < CRC_LEN => self.stats.framing_errors += 1,
            Ok(report) if report.frame_size() - CRC_LEN > self.max_payload_len => {
                self.stats.oversize_frames += 1;
            }
            Ok(report) => {
                let (payload, crc) =
                    self.buf[..report.frame_size()].split_at(report.frame_size() - CRC_LEN);
                if crc16(payload).to_le_bytes() == crc {
                    self.stats.frames_ok += 1;
                    on_payload(payload);
                } else {
                    self.stats.crc_errors += 1;
                }
            }
            Err(_) => self.stats.framing_errors += 1,
        }
        self.buf.clear();
    }
}

impl Default for FrameDecoder {
    /// A decoder with the protocol's limit, [`MAX_PAYLOAD_LEN`].
    fn default() -> Self {
        Self::new(MAX_PAYLOAD_LEN)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(bytes: &[u8]) -> (Vec<Vec<u8>>, FrameStats) {
        let mut decoder = FrameDecoder::default();
        let mut payloads = Vec::new();
        decoder.push(bytes, &mut |p| payloads.push(p.to_vec()));
        (payloads, decoder.stats())
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn every_length_round_trips_within_the_bound() {
        let mut frame = Vec::new();
        for len in 0..=MAX_PAYLOAD_LEN {
            for fill in [0x00u8, 0x5A, 0xFF] {
                let payload: Vec<u8> = (0..len)
                    .map(|i| {
                        if i % 7 == 3 {
                            fill
                        } else {
                            (0xA5 ^ i as u8) | 1
                        }
                    })
                    .collect();
                frame.clear();
                encode_frame(&payload, &mut frame);
                assert!(frame.len() - 1 <= max_encoded_len(len));
                assert_eq!(frame.iter().position(|&b| b == 0), Some(frame.len() - 1));
                let (payloads, stats) = decode_all(&frame);
                assert_eq!(payloads, vec![payload], "len {len}");
                assert_eq!(stats.frames_ok, 1);
            }
        }
    }

    #[test]
    fn empty_frames_are_ignored_and_short_frames_are_framing_errors() {
        let (payloads, stats) = decode_all(&[0, 0, 0, 0x01, 0, 0x02, 0x07, 0]);
        assert!(payloads.is_empty());
        assert_eq!(
            stats,
            FrameStats {
                framing_errors: 2,
                ..FrameStats::default()
            }
        );
    }

    #[test]
    fn oversize_is_dropped_up_to_the_next_delimiter() {
        let mut bytes = vec![0x11u8; max_encoded_len(MAX_PAYLOAD_LEN) + 1];
        bytes.push(0);
        encode_frame(&[0x01], &mut bytes);
        let (payloads, stats) = decode_all(&bytes);
        assert_eq!(payloads, vec![vec![0x01]]);
        assert_eq!(
            stats,
            FrameStats {
                frames_ok: 1,
                oversize_frames: 1,
                ..FrameStats::default()
            }
        );
    }

    #[test]
    fn decoded_payload_over_the_limit_is_oversize() {
        // 1028 bytes with a zero every 200 bytes encode to 1031 bytes: within the encoded
        // bound, but the payload is over MAX_PAYLOAD_LEN.
        let payload: Vec<u8> = (0..MAX_PAYLOAD_LEN + 4)
            .map(|i| if i % 200 == 199 { 0 } else { 0x42 })
            .collect();
        let mut frame = Vec::new();
        encode_frame(&payload, &mut frame);
        assert!(frame.len() - 1 <= max_encoded_len(MAX_PAYLOAD_LEN));
        let (payloads, stats) = decode_all(&frame);
        assert!(payloads.is_empty());
        assert_eq!(
            stats,
            FrameStats {
                oversize_frames: 1,
                ..FrameStats::default()
            }
        );
    }
}
