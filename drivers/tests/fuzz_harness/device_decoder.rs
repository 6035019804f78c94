//! Fuzz body of the simulated firmware's request path: `DeviceDecoder` on arbitrary host
//! bytes, each result handled by a `SimDevice` as the firmware loop does.
//!
//! Shared by `fuzz/fuzz_targets/device_decoder.rs` and `drivers/tests/fuzz_replay.rs`.
//! Invariants: one result per good frame; a decoded request re-encodes to its payload and
//! validates; an error is answered with a NACK naming the message type; the device answers
//! every request with a response that validates and survives its own wire round trip.

use std::sync::OnceLock;

use strapcal_drivers::mock::device::Reply;
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::{DeviceDecoder, FrameDecoder, Response};

use super::wire::check_response;
use strapcal_drivers::SerialNumber;

/// The block every input talks to (drawn once; each input gets a fresh device).
fn spec() -> &'static BlockSpec {
    static SPEC: OnceLock<BlockSpec> = OnceLock::new();
    SPEC.get_or_init(|| BlockSpec::random(7, SerialNumber::parse("FUZZ-0001").expect("serial")))
}

/// Runs one input; panics on a broken invariant.
pub fn run(bytes: &[u8]) {
    let mut decoder = DeviceDecoder::new();
    let mut results = Vec::new();
    decoder.push(bytes, &mut results);
    assert_eq!(decoder.stats().frames_ok, results.len() as u64);

    let mut payloads = Vec::new();
    FrameDecoder::default().push(bytes, &mut |p| payloads.push(p.to_vec()));
    assert_eq!(payloads.len(), results.len());

    let mut device = SimDevice::new(spec().clone());
    for (payload, result) in payloads.iter().zip(results) {
        match result {
            Ok(request) => {
                let mut again = Vec::new();
                request.encode(&mut again);
                assert_eq!(&again, payload, "decode → encode gives the payload back");
                assert!(request.validate().is_ok(), "a decoded request validates");
                if let Reply::Send(response) = device.handle(request) {
                    check_response(&response);
                }
                // A streaming device produces samples that are well-formed SAMPLES.
                if device.is_streaming()
                    && let Some(sample) = device.next_sample()
                {
                    check_response(&Response::Samples(sample));
                }
            }
            Err(error) => {
                assert_eq!(error.message_type, payload.first().copied().unwrap_or(0));
                check_response(&error.to_nack());
            }
        }
    }
}
