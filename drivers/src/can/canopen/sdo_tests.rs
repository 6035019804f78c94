//! Tests of the SDO server against the client transfer, byte for byte per CiA 301.

use std::collections::BTreeMap;

use super::*;
use crate::can::canopen::sdo_client::{SdoFailure, SdoStep, SdoTransfer};

/// Objects 0x2000:0..=3, read-write; 0x1000:0 read-only.
#[derive(Default)]
struct Od(BTreeMap<(u16, u8), Vec<u8>>);

impl ObjectAccess for Od {
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, SdoAbort> {
        match (index, sub) {
            (0x1000, 0) => Ok(vec![0x91, 0x01, 0, 0]),
            (0x2000, 0..=3) => Ok(self.0.get(&(index, sub)).cloned().unwrap_or_default()),
            (0x2000, _) => Err(SdoAbort::SUB_INDEX_DOES_NOT_EXIST),
            _ => Err(SdoAbort::OBJECT_DOES_NOT_EXIST),
        }
    }
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        match (index, sub) {
            (0x1000, 0) => Err(SdoAbort::READ_ONLY),
            (0x2000, 0..=3) => {
                self.0.insert((index, sub), data.to_vec());
                Ok(())
            }
            (0x2000, _) => Err(SdoAbort::SUB_INDEX_DOES_NOT_EXIST),
            _ => Err(SdoAbort::OBJECT_DOES_NOT_EXIST),
        }
    }
}

/// Runs one transfer to the end; also returns how many request frames it took.
fn run(
    server: &mut SdoServer,
    od: &mut Od,
    (mut transfer, first): (SdoTransfer, [u8; 8]),
) -> (Result<Vec<u8>, SdoFailure>, usize) {
    let mut request = first;
    let mut frames = 0;
    loop {
        frames += 1;
        let response = server.handle(&request, od).expect("server answers");
        match transfer.on_response(&response) {
            Ok(SdoStep::Send(next)) => request = next,
            Ok(SdoStep::Done(data)) => return (Ok(data), frames),
            Err(failure) => return (Err(failure), frames),
        }
    }
}

#[test]
fn every_length_round_trips_expedited_or_segmented() {
    let mut server = SdoServer::new();
    let mut od = Od::default();
    for len in 0..=64usize {
        let data: Vec<u8> = (0..len).map(|i| (i * 37 + len) as u8).collect();
        let (written, frames) = run(
            &mut server,
            &mut od,
            SdoTransfer::download(0x2000, 1, &data),
        );
        assert_eq!(written, Ok(Vec::new()), "download of {len} bytes");
        let expected = if (1..=4).contains(&len) {
            1
        } else {
            1 + len.div_ceil(7).max(1)
        };
        assert_eq!(frames, expected, "{len} bytes");
        let (read, _) = run(&mut server, &mut od, SdoTransfer::upload(0x2000, 1));
        assert_eq!(read, Ok(data), "upload of {len} bytes");
    }
}

#[test]
fn wire_bytes_follow_cia_301() {
    let mut server = SdoServer::new();
    let mut od = Od::default();
    // Expedited upload of 4 bytes: 0x43, index LE, sub, data.
    let response = server.handle(&[0x40, 0x00, 0x10, 0, 0, 0, 0, 0], &mut od);
    assert_eq!(response, Some([0x43, 0x00, 0x10, 0, 0x91, 0x01, 0, 0]));
    // Expedited download of 2 bytes: 0x2B; answer 0x60.
    let response = server.handle(&[0x2B, 0x00, 0x20, 2, 0x34, 0x12, 0, 0], &mut od);
    assert_eq!(response, Some([0x60, 0x00, 0x20, 2, 0, 0, 0, 0]));
    assert_eq!(od.0[&(0x2000, 2)], [0x34, 0x12]);
    // Segmented upload of "ABCDEFGHIJ": 0x41 + size, then segments with toggles 0 and 1, the last one with 4 unused bytes.
    od.0.insert((0x2000, 3), b"ABCDEFGHIJ".to_vec());
    let r = server
        .handle(&[0x40, 0x00, 0x20, 3, 0, 0, 0, 0], &mut od)
        .unwrap();
    assert_eq!(r, [0x41, 0x00, 0x20, 3, 10, 0, 0, 0]);
    let r = server
        .handle(&[0x60, 0, 0, 0, 0, 0, 0, 0], &mut od)
        .unwrap();
    assert_eq!(r, [0x00, b'A', b'B', b'C', b'D', b'E', b'F', b'G']);
    let r = server
        .handle(&[0x70, 0, 0, 0, 0, 0, 0, 0], &mut od)
        .unwrap();
    assert_eq!(r, [0x10 | (4 << 1) | 1, b'H', b'I', b'J', 0, 0, 0, 0]);
}

#[test]
fn aborts_carry_the_cia_301_codes() {
    let mut server = SdoServer::new();
    let mut od = Od::default();
    let cases = [
        (
            SdoTransfer::upload(0x3000, 0),
            SdoAbort::OBJECT_DOES_NOT_EXIST,
        ),
        (
            SdoTransfer::upload(0x2000, 9),
            SdoAbort::SUB_INDEX_DOES_NOT_EXIST,
        ),
        (SdoTransfer::download(0x1000, 0, &[1]), SdoAbort::READ_ONLY),
    ];
    for (transfer, code) in cases {
        let (result, _) = run(&mut server, &mut od, transfer);
        let failure = result.unwrap_err();
        assert_eq!((failure.code, failure.by_server), (code, true));
        assert_eq!(
            server.handle(&abort_frame(0, 0, code), &mut od),
            None,
            "an abort from the client is not answered"
        );
    }
    // A repeated toggle bit aborts with 0x05030000.
    server.handle(&[0x40, 0x00, 0x20, 3, 0, 0, 0, 0], &mut od);
    od.0.insert((0x2000, 3), vec![7; 20]);
    server.handle(&[0x40, 0x00, 0x20, 3, 0, 0, 0, 0], &mut od);
    server.handle(&[0x60, 0, 0, 0, 0, 0, 0, 0], &mut od);
    let r = server
        .handle(&[0x60, 0, 0, 0, 0, 0, 0, 0], &mut od)
        .unwrap();
    assert_eq!(r, abort_frame(0x2000, 3, SdoAbort::TOGGLE_NOT_ALTERNATED));
    assert_eq!(SdoAbort::GENERAL.to_string(), "0x08000000 (general error)");
    assert_eq!(SdoAbort::TIMEOUT.0, 0x0504_0000);
}

#[test]
fn random_requests_and_responses_never_panic() {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut server = SdoServer::new();
    let mut od = Od::default();
    for _ in 0..20_000 {
        let len = (next() % 10) as usize;
        let mut bytes: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        if let Some(b) = bytes.get_mut(1) {
            *b = 0x00;
        }
        if let Some(b) = bytes.get_mut(2) {
            *b = 0x20;
        }
        let _ = server.handle(&bytes, &mut od);
        let (mut transfer, _) = if next() & 1 == 0 {
            SdoTransfer::upload(0x2000, 1)
        } else {
            SdoTransfer::download(0x2000, 1, &[0; 9])
        };
        for _ in 0..3 {
            let bytes: Vec<u8> = (0..8).map(|_| next() as u8).collect();
            let _ = transfer.on_response(&bytes);
        }
    }
}
