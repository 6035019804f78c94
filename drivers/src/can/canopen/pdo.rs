//! The block's TPDOs: raw ADC codes of the enabled channels with a sample-set counter.
//!
//! One sample set (the codes of the enabled channels at one instant) travels as
//! ⌈enabled / 2⌉ TPDOs, TPDO k on COB-ID 0x180 + 0x100·k + node (k = 0..3):
//!
//! ```text
//! byte 0      sample-set counter (u8, +1 per set, wrapping; 0 at stream start)
//! bytes 1–3   code of enabled channel 2k,   INTEGER24 little-endian
//! bytes 4–6   code of enabled channel 2k+1, INTEGER24 (absent in a last TPDO with one code)
//! ```
//!
//! 24-bit codes fit the block's 24-bit ADC and leave room for the counter, so a lost frame
//! shows as a counter gap or an incomplete set. [`TpdoAssembler`] rebuilds sets and reports
//! either.

/// COB-ID of TPDO `k` (0-based, 0..4) of `node_id`.
pub fn tpdo_cob_id(k: usize, node_id: u8) -> u16 {
    0x180 + 0x100 * k as u16 + u16::from(node_id)
}

/// Which TPDO (0-based) of `node_id` a COB-ID is, if it is one.
pub fn tpdo_number(cob_id: u32, node_id: u8) -> Option<usize> {
    (0..4).find(|&k| u32::from(tpdo_cob_id(k, node_id)) == cob_id)
}

/// Most TPDOs per sample set.
pub const MAX_TPDOS: usize = 4;
/// Most channels a sample set carries (2 per TPDO).
pub const MAX_CHANNELS: usize = 2 * MAX_TPDOS;

/// Largest and smallest INTEGER24 values.
pub const I24_MAX: i32 = (1 << 23) - 1;
/// Smallest INTEGER24 value.
pub const I24_MIN: i32 = -(1 << 23);

/// The TPDOs of one sample set: (TPDO number, data bytes). Codes outside INTEGER24 saturate.
pub fn encode_set(counter: u8, codes: &[i32]) -> Vec<(usize, Vec<u8>)> {
    codes
        .chunks(2)
        .take(MAX_TPDOS)
        .enumerate()
        .map(|(k, pair)| {
            let mut data = Vec::with_capacity(7);
            data.push(counter);
            for &code in pair {
                let code = code.clamp(I24_MIN, I24_MAX);
                data.extend_from_slice(&code.to_le_bytes()[..3]);
            }
            (k, data)
        })
        .collect()
}

/// What went wrong rebuilding sample sets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TpdoError {
    /// The counter jumped: `lost` whole sets are missing.
    Gap {
        /// The counter expected.
        expected: u8,
        /// The counter received.
        got: u8,
        /// Sets missing (mod 256).
        lost: u8,
    },
    /// A set is missing TPDO `missing` (a frame of the set was lost).
    Incomplete {
        /// The set's counter.
        counter: u8,
        /// The TPDO number that did not arrive.
        missing: usize,
    },
    /// A TPDO's length does not fit the channel mask.
    BadLength {
        /// TPDO number.
        tpdo: usize,
        /// Its data length.
        len: usize,
    },
}

/// Rebuilds sample sets from TPDOs, checking counters and completeness.
#[derive(Debug, Clone)]
pub struct TpdoAssembler {
    channels: usize,
    expected: u8,
    next_tpdo: usize,
    codes: Vec<i32>,
}

impl TpdoAssembler {
    /// Sets of `channels` codes (1..=8), counter starting at 0.
    pub fn new(channels: usize) -> Self {
        Self {
            channels: channels.clamp(1, MAX_CHANNELS),
            expected: 0,
            next_tpdo: 0,
            codes: Vec::with_capacity(MAX_CHANNELS),
        }
    }

    fn tpdos(&self) -> usize {
        self.channels.div_ceil(2)
    }

    /// Feeds TPDO `k`'s data; a complete set's codes, when this TPDO completes one.
    pub fn push(&mut self, k: usize, data: &[u8]) -> Result<Option<Vec<i32>>, TpdoError> {
        if k >= self.tpdos() || data.len() != 1 + 3 * (self.channels - 2 * k).min(2) {
            return Err(TpdoError::BadLength {
                tpdo: k,
                len: data.len(),
            });
        }
        let counter = data[0];
        if k != self.next_tpdo {
            let missing = self.next_tpdo;
            self.restart(counter, k, data);
            return Err(TpdoError::Incomplete { counter, missing });
        }
        if counter != self.expected {
            let error = TpdoError::Gap {
                expected: self.expected,
                got: counter,
                lost: counter.wrapping_sub(self.expected),
            };
            self.restart(counter, k, data);
            return Err(error);
        }
        self.take_codes(data);
        if self.next_tpdo < self.tpdos() {
            return Ok(None);
        }
        self.next_tpdo = 0;
        self.expected = counter.wrapping_add(1);
        Ok(Some(std::mem::take(&mut self.codes)))
    }

    fn take_codes(&mut self, data: &[u8]) {
        for code in data[1..].chunks_exact(3) {
            // Sign-extend INTEGER24.
            self.codes
                .push(i32::from_le_bytes([0, code[0], code[1], code[2]]) >> 8);
        }
        self.next_tpdo += 1;
    }

    /// After an error: a first TPDO starts a new set, any other is dropped with its set.
    fn restart(&mut self, counter: u8, k: usize, data: &[u8]) {
        self.codes.clear();
        self.next_tpdo = 0;
        if k == 0 {
            self.expected = counter;
            self.take_codes(data);
        } else {
            self.expected = counter.wrapping_add(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_round_trip_for_every_channel_count() {
        for channels in 1..=8usize {
            let mut assembler = TpdoAssembler::new(channels);
            for set in 0..600u32 {
                let codes: Vec<i32> = (0..channels as i32)
                    .map(|c| {
                        (set as i32 * 9973 + c * 1_000_003) % I24_MAX
                            * if c % 2 == 0 { 1 } else { -1 }
                    })
                    .collect();
                let frames = encode_set(set as u8, &codes);
                assert_eq!(frames.len(), channels.div_ceil(2));
                let mut got = None;
                for (k, data) in frames {
                    got = assembler.push(k, &data).unwrap();
                }
                assert_eq!(got, Some(codes));
            }
        }
        assert_eq!(tpdo_cob_id(3, 5), 0x485);
        assert_eq!(tpdo_number(0x285, 5), Some(1));
        assert_eq!(tpdo_number(0x286, 5), None);
    }

    #[test]
    fn a_lost_frame_is_a_gap_or_an_incomplete_set_and_the_stream_resynchronizes() {
        let mut assembler = TpdoAssembler::new(3);
        let set = |n: u8| encode_set(n, &[1, -2, 3]);
        for (k, d) in set(0) {
            assembler.push(k, &d).unwrap();
        }
        // Set 1 lost entirely.
        let s2 = set(2);
        let err = assembler.push(s2[0].0, &s2[0].1).unwrap_err();
        assert_eq!(
            err,
            TpdoError::Gap {
                expected: 1,
                got: 2,
                lost: 1
            }
        );
        assert_eq!(assembler.push(s2[1].0, &s2[1].1), Ok(Some(vec![1, -2, 3])));
        // TPDO 0 of set 3 lost.
        let s3 = set(3);
        let err = assembler.push(s3[1].0, &s3[1].1).unwrap_err();
        assert_eq!(
            err,
            TpdoError::Incomplete {
                counter: 3,
                missing: 0
            }
        );
        let s4 = set(4);
        assembler.push(s4[0].0, &s4[0].1).unwrap();
        assert_eq!(assembler.push(s4[1].0, &s4[1].1), Ok(Some(vec![1, -2, 3])));
        assert!(matches!(
            assembler.push(0, &[0; 8]),
            Err(TpdoError::BadLength { .. })
        ));
        assert!(matches!(
            assembler.push(7, &[0; 7]),
            Err(TpdoError::BadLength { .. })
        ));
        assert_eq!(encode_set(0, &[I24_MAX + 5])[0].1, [0, 0xFF, 0xFF, 0x7F]);
    }

    #[test]
    fn random_tpdos_never_panic() {
        let mut state = 0x1234_5678_9ABC_DEF1u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for channels in 0..=9 {
            let mut assembler = TpdoAssembler::new(channels);
            for _ in 0..5000 {
                let k = (next() % 6) as usize;
                let data: Vec<u8> = (0..next() % 9).map(|_| next() as u8).collect();
                let _ = assembler.push(k, &data);
            }
        }
    }
}
