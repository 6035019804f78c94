//! The block's TPDOs in compensated output (protocol v2, `docs/protocol.md` §9.7): one
//! COMPENSATED sample (the active model applied, block frame) as four TPDOs.
//!
//! ```text
//! TPDO1  0x180+node  specific force x, y        REAL32 ‖ REAL32, m/s²
//! TPDO2  0x280+node  specific force z, rate x   REAL32 ‖ REAL32, m/s² and rad/s
//! TPDO3  0x380+node  rate y, z                  REAL32 ‖ REAL32, rad/s
//! TPDO4  0x480+node  counter U8, status U8, accelerometer and gyro temperature
//!                    INTEGER16 ‖ INTEGER16 in 0.01 °C (0x8000: not in the model)
//! ```
//!
//! The REAL32 values are the serial COMPENSATED frame's, bit for bit; the temperatures are
//! rounded to 0.01 °C (and clamp at ±327.67 °C). The sample-set counter travels last, so a
//! set completes with TPDO4: a lost TPDO1–3 shows as a TPDO out of order, a lost TPDO4 or a
//! whole lost set as a counter gap. [`CompensatedAssembler`] rebuilds sets and reports either.

use super::pdo::TpdoError;
use crate::board::CompensatedSample;

/// TPDOs per compensated sample.
pub const COMPENSATED_TPDOS: usize = 4;

/// INTEGER16 for "this temperature is not in the model" (and for a NaN).
pub const TEMPERATURE_ABSENT: i16 = i16::MIN;

/// A temperature as INTEGER16 in 0.01 °C: rounded, clamped, NaN as [`TEMPERATURE_ABSENT`].
pub fn encode_temperature(t_c: f32) -> i16 {
    if t_c.is_nan() {
        return TEMPERATURE_ABSENT;
    }
    (f64::from(t_c) * 100.0)
        .round()
        .clamp(-f64::from(i16::MAX), f64::from(i16::MAX)) as i16
}

/// The temperature an INTEGER16 in 0.01 °C stands for (NaN for [`TEMPERATURE_ABSENT`]).
pub fn decode_temperature(raw: i16) -> f32 {
    if raw == TEMPERATURE_ABSENT {
        f32::NAN
    } else {
        (f64::from(raw) / 100.0) as f32
    }
}

/// The four TPDOs (number, data) of one compensated sample with sample-set counter `counter`.
pub fn encode_compensated(counter: u8, s: &CompensatedSample) -> [(usize, Vec<u8>); 4] {
    let pair = |a: f32, b: f32| {
        let mut data = a.to_le_bytes().to_vec();
        data.extend_from_slice(&b.to_le_bytes());
        data
    };
    let [ax, ay, az] = s.accel_mps2;
    let [wx, wy, wz] = s.rate_rad_s;
    let mut last = vec![counter, s.status];
    for t in s.temperature_c {
        last.extend_from_slice(&encode_temperature(t).to_le_bytes());
    }
    [
        (0, pair(ax, ay)),
        (1, pair(az, wx)),
        (2, pair(wy, wz)),
        (3, last),
    ]
}

/// One compensated sample as TPDOs carry it (no board time: the host reconstructs it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompensatedSet {
    /// The sample-set counter (TPDO4 byte 0).
    pub counter: u8,
    /// Status bits (`crate::nvm::CompensationStatus`).
    pub status: u8,
    /// Specific force x, y, z, m/s², block frame.
    pub accel_mps2: [f32; 3],
    /// Angular rate x, y, z, rad/s, block frame.
    pub rate_rad_s: [f32; 3],
    /// Accelerometer and gyro temperature, °C to 0.01 °C (NaN: not in the model).
    pub temperature_c: [f32; 2],
}

/// Rebuilds compensated samples from TPDOs, checking order, length and counters.
///
/// Each lost set is reported once: a TPDO out of order abandons the set being assembled
/// ([`TpdoError::Incomplete`]) and the rest of that set is dropped silently; a counter that
/// jumps over whole sets is a [`TpdoError::Gap`].
#[derive(Debug, Clone, Default)]
pub struct CompensatedAssembler {
    expected: u8,
    next_tpdo: usize,
    /// The set being assembled is broken (already reported); its remaining TPDOs are dropped.
    discard: bool,
    values: Vec<f32>,
}

impl CompensatedAssembler {
    /// An assembler for a stream that starts with counter 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds TPDO `k`'s data; the sample, when this TPDO completes one.
    pub fn push(&mut self, k: usize, data: &[u8]) -> Result<Option<CompensatedSet>, TpdoError> {
        let last = COMPENSATED_TPDOS - 1;
        let len = if k == last { 6 } else { 8 };
        if k > last || data.len() != len {
            return Err(TpdoError::BadLength {
                tpdo: k,
                len: data.len(),
            });
        }
        let mut error = None;
        if k != self.next_tpdo {
            if !self.discard {
                error = Some(TpdoError::Incomplete {
                    counter: self.expected,
                    missing: self.next_tpdo,
                });
                if k != last {
                    // The abandoned set was number `expected`; a TPDO4 would say so itself.
                    self.expected = self.expected.wrapping_add(1);
                }
            }
            self.discard = true;
        }
        if k == 0 {
            self.values.clear();
            self.discard = false;
        }
        self.next_tpdo = k + 1;
        if k < last {
            if !self.discard {
                self.take(data);
            }
            return error.map_or(Ok(None), Err);
        }
        let counter = data[0];
        let expected = self.expected;
        let broken = std::mem::take(&mut self.discard);
        let values = std::mem::take(&mut self.values);
        self.expected = counter.wrapping_add(1);
        self.next_tpdo = 0;
        if let Some(e) = error {
            return Err(e);
        }
        if broken {
            return Ok(None);
        }
        if counter != expected {
            return Err(TpdoError::Gap {
                expected,
                got: counter,
                lost: counter.wrapping_sub(expected),
            });
        }
        let t = |i: usize| decode_temperature(i16::from_le_bytes([data[i], data[i + 1]]));
        Ok(Some(CompensatedSet {
            counter,
            status: data[1],
            accel_mps2: [values[0], values[1], values[2]],
            rate_rad_s: [values[3], values[4], values[5]],
            temperature_c: [t(2), t(4)],
        }))
    }

    fn take(&mut self, data: &[u8]) {
        for v in data.chunks_exact(4) {
            self.values
                .push(f32::from_le_bytes([v[0], v[1], v[2], v[3]]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(n: u32) -> CompensatedSample {
        let x = n as f32;
        CompensatedSample {
            sequence: n,
            timestamp_us: 0,
            status: (n % 4) as u8,
            accel_mps2: [0.1 * x, -9.806_65 + 1e-6 * x, 1e-7 * x],
            rate_rad_s: [7.292e-5, -0.261_799 * x, f32::MIN_POSITIVE],
            temperature_c: [
                25.004 + 0.1 * x,
                if n.is_multiple_of(2) { f32::NAN } else { -40.0 },
            ],
        }
    }

    #[test]
    fn sets_round_trip_with_bit_exact_reals_and_hundredth_degrees() {
        let mut assembler = CompensatedAssembler::new();
        for n in 0..600u32 {
            let s = sample(n);
            let mut got = None;
            for (k, data) in encode_compensated(n as u8, &s) {
                assert!(data.len() <= 8);
                got = assembler.push(k, &data).unwrap();
            }
            let got = got.expect("TPDO4 completes the set");
            assert_eq!(got.counter, n as u8);
            assert_eq!(got.status, s.status);
            assert_eq!(
                got.accel_mps2.map(f32::to_bits),
                s.accel_mps2.map(f32::to_bits)
            );
            assert_eq!(
                got.rate_rad_s.map(f32::to_bits),
                s.rate_rad_s.map(f32::to_bits)
            );
            for (a, b) in got.temperature_c.iter().zip(s.temperature_c) {
                assert!(
                    (a.is_nan() && b.is_nan()) || (a - b).abs() <= 0.005 + 1e-4,
                    "{a} vs {b}"
                );
            }
        }
        assert_eq!(encode_temperature(1e6), i16::MAX);
        assert_eq!(encode_temperature(-1e6), -i16::MAX);
        assert_eq!(encode_temperature(-0.004), 0);
        assert!(decode_temperature(TEMPERATURE_ABSENT).is_nan());
    }

    #[test]
    fn each_lost_set_is_reported_once_and_the_stream_resynchronizes() {
        let mut assembler = CompensatedAssembler::new();
        let mut feed = |n: u8, skip: Option<usize>| {
            encode_compensated(n, &sample(u32::from(n)))
                .into_iter()
                .filter(|(k, _)| Some(*k) != skip)
                .map(|(k, data)| assembler.push(k, &data))
                .collect::<Vec<_>>()
        };
        // Compared as text: a NaN temperature is not equal to itself.
        let ok = |got: &[Result<Option<CompensatedSet>, TpdoError>], n: u8| {
            format!("{:?}", got.last())
                == format!("{:?}", Some(Ok::<_, TpdoError>(Some(decoded(n)))))
        };
        assert!(ok(&feed(0, None), 0));
        // TPDO2 of set 1 lost: one error, the rest of set 1 dropped, set 2 whole.
        let got = feed(1, Some(1));
        let incomplete = |counter, missing| Err(TpdoError::Incomplete { counter, missing });
        assert_eq!(got, [Ok(None), incomplete(1, 1), Ok(None)]);
        assert!(ok(&feed(2, None), 2));
        // TPDO4 of set 3 lost: set 4's TPDO1 reports it, and set 4 arrives whole.
        assert_eq!(feed(3, Some(3)), [Ok(None), Ok(None), Ok(None)]);
        let got = feed(4, None);
        assert_eq!(got[0], incomplete(3, 3));
        assert!(ok(&got, 4), "{got:?}");
        // TPDO1 of set 5 lost.
        assert_eq!(feed(5, Some(0)), [incomplete(5, 0), Ok(None), Ok(None)]);
        // Sets 6 and 7 lost entirely: a gap of two at set 8's TPDO4.
        assert_eq!(
            feed(8, None)[3],
            Err(TpdoError::Gap {
                expected: 6,
                got: 8,
                lost: 2
            })
        );
        assert!(ok(&feed(9, None), 9));
        assert!(matches!(
            assembler.push(3, &[0; 8]),
            Err(TpdoError::BadLength { .. })
        ));
        assert!(matches!(
            assembler.push(4, &[0; 8]),
            Err(TpdoError::BadLength { .. })
        ));
    }

    fn decoded(n: u8) -> CompensatedSet {
        let s = sample(u32::from(n));
        CompensatedSet {
            counter: n,
            status: s.status,
            accel_mps2: s.accel_mps2,
            rate_rad_s: s.rate_rad_s,
            temperature_c: s
                .temperature_c
                .map(|t| decode_temperature(encode_temperature(t))),
        }
    }

    #[test]
    fn random_tpdos_never_panic() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut assembler = CompensatedAssembler::new();
        for _ in 0..20_000 {
            let k = (next() % 6) as usize;
            let data: Vec<u8> = (0..next() % 9).map(|_| next() as u8).collect();
            let _ = assembler.push(k, &data);
        }
    }
}
