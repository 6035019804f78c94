//! The slcan (Lawicel) ASCII line codec, sans-I/O, both directions.
//!
//! Every command and every frame is one ASCII line ended by CR (0x0D); an adapter answers a
//! command with CR (done) or BEL (0x07, refused). Frames are written in hex:
//!
//! ```text
//! t iii l dd…      11-bit data frame  (t1230 = id 0x123, no data; t12321122 = 2 bytes)
//! T iiiiiiii l dd… 29-bit data frame
//! r iii l          11-bit remote request for l bytes
//! R iiiiiiii l     29-bit remote request
//! S0…S8            bitrate 10k 20k 50k 100k 125k 250k 500k 800k 1M (closed channel only)
//! O / C            open / close the channel
//! z / Z            adapter: a t/T (or r/R) was queued for transmission
//! ```
//!
//! A frame line an adapter sends may end in a 4-hex-digit timestamp (ms), which is ignored.
//! The same syntax serves both directions, so [`SlcanDecoder`] reads what a host sends
//! (the simulated adapter) and what an adapter sends (the host).

use std::fmt;

use crate::can::frame::{CanFrame, CanId};

/// CR: ends every line; alone it is an adapter's "done".
pub const CR: u8 = 0x0D;
/// BEL: an adapter's "refused".
pub const BEL: u8 = 0x07;
/// Longest valid line without its CR: `T` + 8 id + 1 length + 16 data + 4 timestamp.
pub const MAX_LINE_LEN: usize = 30;

/// A CAN bitrate an slcan adapter can be set to (`S0`–`S8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SlcanBitrate(u8);

const BITRATES_BPS: [u32; 9] = [
    10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
];

impl SlcanBitrate {
    /// 1 Mbit/s (`S8`), the CANopen maximum.
    pub const MBIT_1: Self = Self(8);
    /// 500 kbit/s (`S6`).
    pub const KBIT_500: Self = Self(6);

    /// The setting for `bits_per_s`, if slcan has one.
    pub fn from_bits_per_s(bits_per_s: u32) -> Option<Self> {
        BITRATES_BPS
            .iter()
            .position(|&b| b == bits_per_s)
            .map(|i| Self(i as u8))
    }

    /// The setting for the digit after `S`.
    pub fn from_code(code: u8) -> Option<Self> {
        (usize::from(code) < BITRATES_BPS.len()).then_some(Self(code))
    }

    /// The digit after `S` (0–8).
    pub fn code(self) -> u8 {
        self.0
    }

    /// The bitrate in bit/s.
    pub fn bits_per_s(self) -> u32 {
        BITRATES_BPS[usize::from(self.0)]
    }
}

/// One slcan line (or a lone BEL), either direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlcanLine {
    /// Host: `Sn`, set the bitrate.
    SetBitrate(SlcanBitrate),
    /// Host: `O`, open the channel.
    Open,
    /// Host: `C`, close the channel.
    Close,
    /// A frame: to transmit (host → adapter) or received (adapter → host).
    Frame(CanFrame),
    /// Adapter: a lone CR, the last command succeeded.
    Ack,
    /// Adapter: BEL, the last command was refused.
    Refused,
    /// Adapter: `z` / `Z`, a standard / extended frame was queued for transmission.
    Queued {
        /// Whether it was a 29-bit frame (`Z`).
        extended: bool,
    },
}

/// Why a line is not slcan.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SlcanParseError {
    /// The line exceeds [`MAX_LINE_LEN`]; it was skipped up to the next CR.
    #[error("slcan line longer than {MAX_LINE_LEN} characters")]
    TooLong,
    /// The line does not follow the syntax.
    #[error("malformed slcan line {line:?}: {why}")]
    Malformed {
        /// The line, lossily as text.
        line: String,
        /// What is wrong.
        why: &'static str,
    },
}

impl SlcanLine {
    /// Appends the line's bytes, CR included, to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Self::SetBitrate(rate) => out.extend_from_slice(&[b'S', b'0' + rate.code(), CR]),
            Self::Open => out.extend_from_slice(b"O\r"),
            Self::Close => out.extend_from_slice(b"C\r"),
            Self::Ack => out.push(CR),
            Self::Refused => out.push(BEL),
            Self::Queued { extended } => {
                out.extend_from_slice(if *extended { b"Z\r" } else { b"z\r" })
            }
            Self::Frame(frame) => {
                let (letter, width) = match (frame.id(), frame.is_remote()) {
                    (CanId::Standard(_), false) => (b't', 3),
                    (CanId::Standard(_), true) => (b'r', 3),
                    (CanId::Extended(_), false) => (b'T', 8),
                    (CanId::Extended(_), true) => (b'R', 8),
                };
                out.push(letter);
                push_hex(out, frame.id().raw(), width);
                push_hex(out, frame.len() as u32, 1);
                for &byte in frame.data() {
                    push_hex(out, u32::from(byte), 2);
                }
                out.push(CR);
            }
        }
    }

    /// Parses one line without its CR. An empty line is [`SlcanLine::Ack`].
    pub fn parse(line: &[u8]) -> Result<Self, SlcanParseError> {
        let bad = |why| SlcanParseError::Malformed {
            line: String::from_utf8_lossy(line).into_owned(),
            why,
        };
        if line.len() > MAX_LINE_LEN {
            return Err(SlcanParseError::TooLong);
        }
        let Some((&command, rest)) = line.split_first() else {
            return Ok(Self::Ack);
        };
        match command {
            b'S' => match rest {
                [digit] if digit.is_ascii_digit() => SlcanBitrate::from_code(digit - b'0')
                    .map(Self::SetBitrate)
                    .ok_or_else(|| bad("bitrate code must be S0 to S8")),
                _ => Err(bad("bitrate command is S followed by one digit")),
            },
            b'O' if rest.is_empty() => Ok(Self::Open),
            b'C' if rest.is_empty() => Ok(Self::Close),
            b'z' if rest.is_empty() => Ok(Self::Queued { extended: false }),
            b'Z' if rest.is_empty() => Ok(Self::Queued { extended: true }),
            b't' | b'r' | b'T' | b'R' => parse_frame(command, rest).map_err(bad).map(Self::Frame),
            _ => Err(bad("unknown command")),
        }
    }
}

fn parse_frame(command: u8, rest: &[u8]) -> Result<CanFrame, &'static str> {
    let extended = command.is_ascii_uppercase();
    let remote = matches!(command, b'r' | b'R');
    let width = if extended { 8 } else { 3 };
    if rest.len() < width + 1 {
        return Err("frame line too short for id and length");
    }
    let raw = hex(&rest[..width]).ok_or("id is not hex")?;
    let len = hex(&rest[width..=width]).ok_or("length is not a hex digit")? as u8;
    if len > 8 {
        return Err("length above 8");
    }
    let id = if extended {
        CanId::extended(raw).map_err(|_| "29-bit id above 0x1FFFFFFF")?
    } else {
        CanId::standard(raw as u16).map_err(|_| "11-bit id above 0x7FF")?
    };
    let payload = &rest[width + 1..];
    let data_chars = if remote { 0 } else { 2 * usize::from(len) };
    // What follows the data is nothing, or a 4-digit timestamp.
    if payload.len() != data_chars && payload.len() != data_chars + 4 {
        return Err("data does not match the length");
    }
    if payload.len() == data_chars + 4 && hex(&payload[data_chars..]).is_none() {
        return Err("timestamp is not hex");
    }
    if remote {
        return CanFrame::remote(id, len).map_err(|_| "bad remote frame");
    }
    let mut data = [0u8; 8];
    for (i, pair) in payload[..data_chars].chunks_exact(2).enumerate() {
        data[i] = hex(pair).ok_or("data is not hex")? as u8;
    }
    CanFrame::new(id, &data[..usize::from(len)]).map_err(|_| "bad data frame")
}

fn hex(digits: &[u8]) -> Option<u32> {
    digits.iter().try_fold(0u32, |acc, &d| {
        let v = (d as char).to_digit(16)?;
        Some(acc << 4 | v)
    })
}

fn push_hex(out: &mut Vec<u8>, value: u32, width: usize) {
    const DIGITS: &[u8; 16] = b"0123456789ABCDEF";
    for shift in (0..width).rev() {
        out.push(DIGITS[((value >> (4 * shift)) & 0xF) as usize]);
    }
}

impl fmt::Display for SlcanLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut bytes = Vec::new();
        self.encode(&mut bytes);
        write!(f, "{:?}", String::from_utf8_lossy(&bytes))
    }
}

/// Splits a byte stream into slcan lines (CR-terminated; BEL stands alone).
#[derive(Debug, Default)]
pub struct SlcanDecoder {
    line: Vec<u8>,
    overlong: bool,
    malformed: u64,
}

impl SlcanDecoder {
    /// A decoder at the start of a line.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds `bytes`; appends each complete line (or why it is not one) to `out`.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Result<SlcanLine, SlcanParseError>>) {
        for &byte in bytes {
            match byte {
                BEL => out.push(Ok(SlcanLine::Refused)),
                CR => {
                    let parsed = if self.overlong {
                        Err(SlcanParseError::TooLong)
                    } else {
                        SlcanLine::parse(&self.line)
                    };
                    if parsed.is_err() {
                        self.malformed += 1;
                    }
                    out.push(parsed);
                    self.line.clear();
                    self.overlong = false;
                }
                // Some adapters end lines with CR LF; LF alone carries nothing.
                b'\n' => {}
                _ if self.line.len() >= MAX_LINE_LEN => self.overlong = true,
                _ => self.line.push(byte),
            }
        }
    }

    /// Lines that did not parse, so far.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(bytes: &[u8]) -> Vec<Result<SlcanLine, SlcanParseError>> {
        let mut decoder = SlcanDecoder::new();
        let mut out = Vec::new();
        decoder.push(bytes, &mut out);
        out
    }

    fn encoded(line: SlcanLine) -> Vec<u8> {
        let mut out = Vec::new();
        line.encode(&mut out);
        out
    }

    #[test]
    fn encodes_the_lawicel_examples() {
        let std = CanFrame::standard(0x123, &[0x11, 0x22]).unwrap();
        assert_eq!(encoded(SlcanLine::Frame(std)), b"t12321122\r");
        let ext = CanFrame::new(CanId::Extended(0x12AB_CDEF), &[0xAA, 0x55]).unwrap();
        assert_eq!(encoded(SlcanLine::Frame(ext)), b"T12ABCDEF2AA55\r");
        let rtr = CanFrame::remote(CanId::Standard(0x7FF), 3).unwrap();
        assert_eq!(encoded(SlcanLine::Frame(rtr)), b"r7FF3\r");
        let ertr = CanFrame::remote(CanId::Extended(1), 0).unwrap();
        assert_eq!(encoded(SlcanLine::Frame(ertr)), b"R000000010\r");
        assert_eq!(
            encoded(SlcanLine::SetBitrate(SlcanBitrate::MBIT_1)),
            b"S8\r"
        );
        assert_eq!(encoded(SlcanLine::Open), b"O\r");
        assert_eq!(encoded(SlcanLine::Close), b"C\r");
        assert_eq!(encoded(SlcanLine::Refused), [BEL]);
        assert_eq!(encoded(SlcanLine::Queued { extended: true }), b"Z\r");
    }

    #[test]
    fn parses_both_directions_and_ignores_timestamps() {
        let got = lines(b"S6\rO\r\r\x07z\rt1230\rt12321122ABCD\r\nC\r");
        let frame = CanFrame::standard(0x123, &[0x11, 0x22]).unwrap();
        assert_eq!(
            got,
            [
                Ok(SlcanLine::SetBitrate(SlcanBitrate::KBIT_500)),
                Ok(SlcanLine::Open),
                Ok(SlcanLine::Ack),
                Ok(SlcanLine::Refused),
                Ok(SlcanLine::Queued { extended: false }),
                Ok(SlcanLine::Frame(CanFrame::standard(0x123, &[]).unwrap())),
                Ok(SlcanLine::Frame(frame)),
                Ok(SlcanLine::Close),
            ]
        );
        assert_eq!(
            SlcanBitrate::from_bits_per_s(125_000).map(|b| b.code()),
            Some(4)
        );
        assert_eq!(SlcanBitrate::from_bits_per_s(33_333), None);
    }

    #[test]
    fn malformed_lines_are_errors_and_the_next_line_parses() {
        for bad in [
            &b"S9"[..],
            b"S",
            b"t12",
            b"t8000",
            b"t1239",
            b"t1232112",
            b"t12321122A",
            b"tXYZ0",
            b"T2000000000",
            b"t1231GG",
            b"Q",
            b"O1",
            b"t1230ABCX",
        ] {
            let mut input = bad.to_vec();
            input.extend_from_slice(b"\rO\r");
            let got = lines(&input);
            assert!(
                got[0].is_err(),
                "{:?} parsed as {:?}",
                String::from_utf8_lossy(bad),
                got[0]
            );
            assert_eq!(got[1], Ok(SlcanLine::Open));
        }
        let mut long = vec![b't'; 100];
        long.extend_from_slice(b"\rC\r");
        assert_eq!(
            lines(&long),
            [Err(SlcanParseError::TooLong), Ok(SlcanLine::Close)]
        );
    }

    #[test]
    fn random_bytes_never_panic_and_frames_round_trip() {
        // Seeded xorshift: replayable without a dependency.
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut decoder = SlcanDecoder::new();
        let mut out = Vec::new();
        for _ in 0..2000 {
            let bytes: Vec<u8> = (0..(next() % 40)).map(|_| next() as u8).collect();
            decoder.push(&bytes, &mut out);
        }
        for _ in 0..2000 {
            let r = next();
            let len = (r % 9) as usize;
            let data: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            let id = if r & 0x100 != 0 {
                CanId::Extended((next() as u32) & 0x1FFF_FFFF)
            } else {
                CanId::Standard((next() as u16) & 0x7FF)
            };
            let frame = if r & 0x200 != 0 {
                CanFrame::remote(id, len as u8).unwrap()
            } else {
                CanFrame::new(id, &data).unwrap()
            };
            assert_eq!(
                lines(&encoded(SlcanLine::Frame(frame))),
                [Ok(SlcanLine::Frame(frame))]
            );
        }
    }
}
