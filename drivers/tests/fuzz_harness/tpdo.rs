//! Fuzz body of the TPDO decoder: `TpdoAssembler` on arbitrary TPDO numbers and data.
//!
//! Shared by `fuzz/fuzz_targets/tpdo_decode.rs` and `drivers/tests/fuzz_replay.rs`.
//! Input: one byte for the channel count, then records `[k, len, data…]`. Invariants: a
//! completed set has one INTEGER24 code per channel and `encode_set` of it reproduces the
//! TPDO that completed it; a gap reports `lost = got − expected`.

use strapcal_drivers::can::canopen::pdo::{
    I24_MAX, I24_MIN, MAX_CHANNELS, TpdoAssembler, TpdoError, encode_set,
};

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Some((&channels, mut rest)) = data.split_first() else {
        return;
    };
    let channels = usize::from(channels) % (MAX_CHANNELS + 1);
    let mut assembler = TpdoAssembler::new(channels);
    let channels = channels.clamp(1, MAX_CHANNELS);
    while let [k, len, tail @ ..] = rest {
        let len = usize::from(*len).min(tail.len()) % 10;
        let (frame, next) = tail.split_at(len);
        rest = next;
        let k = usize::from(*k % 6);
        match assembler.push(k, frame) {
            Ok(Some(codes)) => {
                assert_eq!(codes.len(), channels, "one code per channel");
                assert!(codes.iter().all(|c| (I24_MIN..=I24_MAX).contains(c)));
                let tpdos = encode_set(frame[0], &codes);
                assert_eq!(
                    tpdos.last().map(|(n, d)| (*n, d.as_slice())),
                    Some((k, frame))
                );
            }
            Ok(None) => assert!(k < channels.div_ceil(2) - 1, "TPDO {k} cannot be the last"),
            Err(TpdoError::Gap {
                expected,
                got,
                lost,
            }) => {
                assert_eq!(lost, got.wrapping_sub(expected));
                assert_ne!(lost, 0);
            }
            Err(TpdoError::Incomplete { counter, .. }) => assert_eq!(counter, frame[0]),
            Err(TpdoError::BadLength { tpdo, len }) => {
                assert_eq!((tpdo, len), (k, frame.len()));
            }
        }
    }
}
