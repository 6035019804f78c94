//! Fuzz bodies of the SDO client and server (`SdoTransfer`, `SdoServer`) on arbitrary frames.
//!
//! Shared by `fuzz/fuzz_targets/sdo_{client,server}.rs` and `drivers/tests/fuzz_replay.rs`.
//! Client invariants: a finished transfer answers nothing but aborts afterwards; an upload
//! never yields more than `MAX_TRANSFER_LEN` bytes (4 when expedited); every request it asks
//! to send has a client command specifier of its phase. Server invariants (against the
//! simulated block's real object dictionary): an acknowledged expedited download stored the
//! bytes; an expedited upload answers the stored value; only a client abort goes unanswered.
//! Both (in the client target): the input's bytes, downloaded through client and server,
//! upload back the same.

use std::sync::OnceLock;

use strapcal_drivers::SerialNumber;
use strapcal_drivers::can::canopen::od::{Access, ObjectDictionary};
use strapcal_drivers::can::canopen::sdo::MAX_TRANSFER_LEN;
use strapcal_drivers::can::canopen::{SdoServer, SdoStep, SdoTransfer};
use strapcal_drivers::mock::canopen_node::CanopenBlock;
use strapcal_drivers::mock::{BlockSpec, SimDevice};

/// Splits `bytes` into frames of `len` (1..=9) bytes: 8 is a CAN SDO frame, others are not.
fn frames(bytes: &[u8], len: usize) -> std::slice::Chunks<'_, u8> {
    bytes.chunks(len)
}

/// The simulated block every input talks to (drawn once; each input gets a fresh node).
fn block() -> CanopenBlock {
    static SPEC: OnceLock<BlockSpec> = OnceLock::new();
    let spec = SPEC
        .get_or_init(|| BlockSpec::random(7, SerialNumber::parse("FUZZ-0001").expect("serial")));
    CanopenBlock::new(SimDevice::new(spec.clone()), 1)
}

/// The SDO client fed arbitrary responses. Input: `[kind, index_lo, index_hi, sub, n,
/// frame_len, responses…]`; kind even = upload, odd = download of `n`·7 bytes.
pub fn client(data: &[u8]) {
    let [kind, lo, hi, sub, n, frame_len, responses @ ..] = data else {
        return;
    };
    let index = u16::from_le_bytes([*lo, *hi]);
    let upload = kind % 2 == 0;
    let value: Vec<u8> = (0..usize::from(*n) * 7).map(|i| i as u8).collect();
    let (mut transfer, first) = if upload {
        SdoTransfer::upload(index, *sub)
    } else {
        SdoTransfer::download(index, *sub, &value)
    };
    assert_eq!(transfer.object(), (index, *sub));
    assert_eq!(first[0] >> 5, if upload { 2 } else { 1 });
    let mut finished = false;
    for response in frames(responses, usize::from(*frame_len % 9) + 1) {
        let step = transfer.on_response(response);
        if finished {
            assert!(step.is_err(), "a finished transfer accepted {response:?}");
            continue;
        }
        match step {
            Ok(SdoStep::Send(request)) => {
                let ccs = request[0] >> 5;
                assert_eq!(
                    ccs,
                    if upload { 3 } else { 0 },
                    "segment request {request:?}"
                );
            }
            Ok(SdoStep::Done(bytes)) => {
                finished = true;
                if upload {
                    assert!(bytes.len() <= MAX_TRANSFER_LEN);
                } else {
                    assert!(bytes.is_empty());
                }
            }
            Err(failure) => {
                finished = true;
                assert_eq!(failure.by_server, failure.send.is_none());
                if let Some(abort) = failure.send {
                    assert_eq!(abort[0], 0x80);
                    assert_eq!(&abort[1..4], &[*lo, *hi, *sub]);
                }
            }
        }
    }
    round_trip(responses);
}

/// The SDO server fed arbitrary requests, once in front of the simulated block's
/// application (`CanopenBlock`: writes reach the device) and once in front of a copy of its
/// bare object dictionary (where a write is a store). Input: `[frame_len, requests…]`.
pub fn server(data: &[u8]) {
    let Some((&frame_len, requests)) = data.split_first() else {
        return;
    };
    let mut block = block();
    let mut od = block.dictionary().clone();
    let mut block_server = SdoServer::new();
    let mut server = SdoServer::new();
    for request in frames(requests, usize::from(frame_len % 9) + 1) {
        let block_reply = block_server.handle(request, &mut block);
        assert_eq!(
            block_reply.is_none(),
            request.len() == 8 && request[0] >> 5 == 4,
            "only a client abort goes unanswered"
        );
        let reply = server.handle(request, &mut od);
        let Ok(req) = <[u8; 8]>::try_from(request) else {
            assert_eq!(reply.map(|r| r[0]), Some(0x80), "a short frame is aborted");
            continue;
        };
        let (index, sub) = (u16::from_le_bytes([req[1], req[2]]), req[3]);
        let ccs = req[0] >> 5;
        if ccs == 4 {
            assert_eq!(reply, None, "a client abort is not answered");
            continue;
        }
        let reply = reply.expect("every request but an abort is answered");
        match ccs {
            1 if req[0] & 2 != 0 && reply[0] == 0x60 => {
                let n = if req[0] & 1 != 0 {
                    4 - usize::from((req[0] >> 2) & 3)
                } else {
                    4
                };
                let stored = od.get(index, sub).expect("a written entry exists");
                assert_eq!(stored.value, &req[4..4 + n], "expedited download stored");
            }
            2 if reply[0] & 0xE3 == 0x43 => {
                let n = 4 - usize::from((reply[0] >> 2) & 3);
                let stored = od.get(index, sub).expect("an uploaded entry exists");
                assert_eq!(
                    stored.value,
                    &reply[4..4 + n],
                    "expedited upload answers the value"
                );
            }
            _ => {}
        }
    }
}

/// Downloads `value` (cut to the transfer limit) through client and server into a
/// variable-length entry and uploads it back; panics unless the same bytes return.
pub fn round_trip(value: &[u8]) {
    let value = &value[..value.len().min(MAX_TRANSFER_LEN)];
    let mut od = ObjectDictionary::new();
    od.insert_var(0x2F00, 1, Access::ReadWrite, Vec::new());
    let mut server = SdoServer::new();
    let mut exchange = |transfer: &mut SdoTransfer, first: [u8; 8]| {
        let mut request = first;
        for _ in 0..=MAX_TRANSFER_LEN {
            let reply = server.handle(&request, &mut od).expect("server answers");
            match transfer.on_response(&reply) {
                Ok(SdoStep::Send(next)) => request = next,
                Ok(SdoStep::Done(bytes)) => return bytes,
                Err(failure) => panic!("transfer of {} bytes failed: {failure:?}", value.len()),
            }
        }
        panic!("transfer did not finish");
    };
    let (mut down, first) = SdoTransfer::download(0x2F00, 1, value);
    assert!(exchange(&mut down, first).is_empty());
    let (mut up, first) = SdoTransfer::upload(0x2F00, 1);
    assert_eq!(exchange(&mut up, first), value, "download then upload");
}
