//! Stream decoders: bytes in, typed messages out, for each end of the link.
//!
//! [`HostDecoder`] (station side) turns board bytes into [`Response`]s and keeps the
//! [`LinkStats`] counters, including lost SAMPLES from sequence gaps; [`DeviceDecoder`]
//! (firmware / simulated block side) turns host bytes into [`Request`]s.

use super::frame::{FrameDecoder, FrameStats, MAX_PAYLOAD_LEN};
use super::message::{MessageError, Request, Response};
use crate::board::LinkStats;

/// Host-side decoder: frames → responses, with link counters and sample-sequence tracking.
///
/// Sequence tracking: after [`HostDecoder::expect_stream_start`] the next SAMPLES is expected
/// to carry sequence 0, and each later one the previous + 1 (mod 2^32). A SAMPLES whose
/// sequence is `k` ahead of the expected one (`0 < k < 2^31`) adds `k` to
/// [`LinkStats::lost_samples`]. A sequence behind the expected one (a board that restarted
/// its stream without the host asking) is not counted; tracking resynchronizes on it. Before
/// the first `expect_stream_start`, the first SAMPLES sets the expectation.
///
/// Sample shape: once told the board's ADC resolution ([`HostDecoder::expect_adc_bits`], from
/// IDENTITY) and the active configuration's width ([`HostDecoder::expect_sample_width`], from
/// CONFIGURE), a SAMPLES whose code count differs, or with a code outside the signed
/// `adc_bits` range (docs/protocol.md §4.2: codes are sign-extended), is malformed: counted
/// in [`LinkStats::malformed`] and dropped, never handed up. This is a second check behind
/// CRC-16: a damaged frame that passes the CRC by chance (≈ 2⁻¹⁶) carries random high bits,
/// which a 24-bit code in 32 bits exposes with probability 1 − 2⁻⁸ per damaged code.
#[derive(Debug)]
pub struct HostDecoder {
    frames: FrameDecoder,
    malformed: u64,
    lost_samples: u64,
    next_sequence: Option<u32>,
    shape: SampleShape,
    last_error: Option<MessageError>,
    recent_errors: Vec<MessageError>,
}

/// What a valid SAMPLES looks like, as far as the host knows yet.
#[derive(Debug, Clone, Copy, Default)]
struct SampleShape {
    /// Codes per frame (popcount of the active channel mask).
    width: Option<usize>,
    /// Signed code range `[min, max]` of the ADC.
    code_range: Option<(i32, i32)>,
}

impl SampleShape {
    /// Why `sample` cannot be a frame of this shape, if it cannot.
    fn violation(&self, sample: &crate::board::Sample) -> Option<String> {
        if let Some(width) = self.width
            && sample.codes.len() != width
        {
            return Some(format!(
                "SAMPLES sequence {} carries {} codes; the configuration enables {width}",
                sample.sequence,
                sample.codes.len()
            ));
        }
        let (min, max) = self.code_range?;
        let (k, code) = sample
            .codes
            .iter()
            .enumerate()
            .find(|&(_, &c)| c < min || c > max)?;
        Some(format!(
            "SAMPLES sequence {}: code {k} = {code} is outside the ADC's range {min} … {max}",
            sample.sequence
        ))
    }
}

/// How many malformed-message errors [`HostDecoder`] keeps for [`HostDecoder::take_errors`].
const RECENT_ERRORS: usize = 16;

impl HostDecoder {
    /// A decoder with the protocol's payload limit and zeroed counters.
    pub fn new() -> Self {
        Self {
            frames: FrameDecoder::new(MAX_PAYLOAD_LEN),
            malformed: 0,
            lost_samples: 0,
            next_sequence: None,
            shape: SampleShape::default(),
            last_error: None,
            recent_errors: Vec::new(),
        }
    }

    /// Feeds bytes from the board; appends every decoded response to `out`, in order.
    ///
    /// Frames that fail COBS/CRC are counted by the frame layer; payloads that pass CRC but
    /// are not a valid response are counted in [`LinkStats::malformed`] and dropped.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Response>) {
        let Self {
            frames,
            malformed,
            lost_samples,
            next_sequence,
            shape,
            last_error,
            recent_errors,
        } = self;
        let checked = |payload: &[u8]| {
            let response = Response::decode(payload)?;
            if let Response::Samples(sample) = &response
                && let Some(why) = shape.violation(sample)
            {
                return Err(MessageError::new(
                    super::msg::SAMPLES,
                    super::NackCode::BadParameter,
                    why,
                ));
            }
            Ok(response)
        };
        frames.push(bytes, &mut |payload| match checked(payload) {
            Ok(response) => {
                let sequence = match &response {
                    Response::Samples(sample) => Some(sample.sequence),
                    Response::Compensated(sample) => Some(sample.sequence),
                    _ => None,
                };
                if let Some(sequence) = sequence {
                    if let Some(expected) = *next_sequence {
                        let gap = sequence.wrapping_sub(expected);
                        if gap < 1 << 31 {
                            *lost_samples += u64::from(gap);
                        }
                    }
                    *next_sequence = Some(sequence.wrapping_add(1));
                }
                out.push(response);
            }
            Err(error) => {
                tracing::debug!(%error, "dropping malformed board message");
                *malformed += 1;
                if recent_errors.len() == RECENT_ERRORS {
                    recent_errors.remove(0);
                }
                recent_errors.push(error.clone());
                *last_error = Some(error);
            }
        });
    }

    /// The next SAMPLES starts a new stream: its sequence is expected to be 0. Call when
    /// sending START_STREAM.
    pub fn expect_stream_start(&mut self) {
        self.next_sequence = Some(0);
    }

    /// The board's ADC resolution (IDENTITY's `adc_bits`, 2 … 32): later SAMPLES with a code
    /// outside `−2^(bits−1) … 2^(bits−1) − 1` are malformed.
    pub fn expect_adc_bits(&mut self, adc_bits: u8) {
        let bits = u32::from(adc_bits.clamp(2, 32));
        let max = ((1i64 << (bits - 1)) - 1) as i32;
        self.shape.code_range = Some((-max - 1, max));
    }

    /// The active configuration enables `width` channels (popcount of CONFIGURE's mask):
    /// later SAMPLES with another code count are malformed.
    pub fn expect_sample_width(&mut self, width: usize) {
        self.shape.width = Some(width);
    }

    /// Link counters since construction.
    pub fn stats(&self) -> LinkStats {
        let frames = self.frames.stats();
        LinkStats {
            frames_ok: frames.frames_ok,
            crc_errors: frames.crc_errors,
            framing_errors: frames.framing_errors,
            oversize_frames: frames.oversize_frames,
            malformed: self.malformed,
            lost_samples: self.lost_samples,
        }
    }

    /// The malformed-message errors since the last call (at most the 16 most recent), oldest
    /// first: a host waiting for an answer can tell a malformed answer from none at all.
    pub fn take_errors(&mut self) -> Vec<MessageError> {
        std::mem::take(&mut self.recent_errors)
    }

    /// The most recent malformed-message error, for diagnostics.
    pub fn last_error(&self) -> Option<&MessageError> {
        self.last_error.as_ref()
    }
}

impl Default for HostDecoder {
    fn default() -> Self {
        Self::new()
    }
}

/// Board-side decoder (firmware, simulated block): frames → requests.
///
/// Every frame that passes CRC yields one item: the request, or the [`MessageError`] to answer
/// with a NACK ([`MessageError::to_nack`]). Frames that fail COBS/CRC yield nothing (the board
/// stays silent and the host times out) and are only counted.
#[derive(Debug)]
pub struct DeviceDecoder {
    frames: FrameDecoder,
}

impl DeviceDecoder {
    /// A decoder with the protocol's payload limit.
    pub fn new() -> Self {
        Self {
            frames: FrameDecoder::new(MAX_PAYLOAD_LEN),
        }
    }

    /// Feeds bytes from the host; appends one result per good frame to `out`, in order.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Result<Request, MessageError>>) {
        self.frames
            .push(bytes, &mut |payload| out.push(Request::decode(payload)));
    }

    /// Frame-layer counters since construction.
    pub fn stats(&self) -> FrameStats {
        self.frames.stats()
    }
}

impl Default for DeviceDecoder {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::Sample;

    fn samples_stream(sequences: &[u32]) -> Vec<u8> {
        let mut bytes = Vec::new();
        for &sequence in sequences {
            Response::Samples(Sample {
                sequence,
                timestamp_us: 0,
                codes: vec![1],
            })
            .write_frame(&mut bytes);
        }
        bytes
    }

    fn lost_after(start: bool, sequences: &[u32]) -> u64 {
        let mut decoder = HostDecoder::new();
        if start {
            decoder.expect_stream_start();
        }
        decoder.push(&samples_stream(sequences), &mut Vec::new());
        decoder.stats().lost_samples
    }

    #[test]
    fn sequence_gaps_count_lost_samples() {
        assert_eq!(lost_after(true, &[0, 1, 2, 3]), 0);
        assert_eq!(lost_after(true, &[2, 3, 7]), 2 + 3);
        assert_eq!(lost_after(false, &[5, 6, 9]), 2);
        // A first sequence far from 0 after a stream start reads as "behind": resync, not loss.
        assert_eq!(lost_after(true, &[u32::MAX - 1, u32::MAX, 0, 2]), 1);
        assert_eq!(lost_after(false, &[u32::MAX - 1, u32::MAX, 0, 2]), 1);
        assert_eq!(lost_after(false, &[100, 101, 0, 1]), 0); // restart without expect_stream_start
    }

    fn sample_frame(codes: Vec<i32>) -> Vec<u8> {
        let mut bytes = Vec::new();
        Response::Samples(Sample {
            sequence: 0,
            timestamp_us: 0,
            codes,
        })
        .write_frame(&mut bytes);
        bytes
    }

    #[test]
    fn samples_outside_the_adc_range_or_width_are_malformed_once_the_shape_is_known() {
        let full = (1 << 23) - 1;
        let accepted = |decoder: &mut HostDecoder, codes: Vec<i32>| {
            let mut out = Vec::new();
            decoder.push(&sample_frame(codes), &mut out);
            out.len()
        };
        // Before IDENTITY and CONFIGURE nothing is known: any code, any width.
        let mut decoder = HostDecoder::new();
        assert_eq!(accepted(&mut decoder, vec![i32::MAX, 5]), 1);
        decoder.expect_adc_bits(24);
        decoder.expect_sample_width(2);
        // Saturated codes are at the limits, and valid.
        assert_eq!(accepted(&mut decoder, vec![full, -full - 1]), 1);
        assert_eq!(accepted(&mut decoder, vec![full + 1, 0]), 0);
        assert_eq!(accepted(&mut decoder, vec![0, -full - 2]), 0);
        assert_eq!(accepted(&mut decoder, vec![0, 0, 0]), 0);
        assert_eq!(decoder.stats().malformed, 3);
        let errors = decoder.take_errors();
        assert!(
            errors[0].reason.contains("code 0 = 8388608"),
            "{}",
            errors[0]
        );
        assert!(
            errors[2].reason.contains("carries 3 codes"),
            "{}",
            errors[2]
        );
        // 32-bit boards use the whole i32 range.
        decoder.expect_adc_bits(32);
        assert_eq!(accepted(&mut decoder, vec![i32::MAX, i32::MIN]), 1);
    }

    #[test]
    fn malformed_payloads_are_counted_not_returned() {
        let mut bytes = Vec::new();
        super::super::encode_frame(&[0x83, 1, 2, 3], &mut bytes);
        super::super::encode_frame(&[0x01], &mut bytes);
        let mut decoder = HostDecoder::new();
        let mut out = Vec::new();
        decoder.push(&bytes, &mut out);
        assert!(out.is_empty());
        assert_eq!(decoder.stats().frames_ok, 2);
        assert_eq!(decoder.stats().malformed, 2);
        assert_eq!(decoder.last_error().map(|e| e.message_type), Some(0x01));
    }
}
