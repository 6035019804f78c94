//! Fuzz body of the simulated block description (`BlockSpec::from_toml`, docs/block.md).
//!
//! Shared by `fuzz/fuzz_targets/block_toml.rs` and `drivers/tests/fuzz_replay.rs`.
//! Invariants: an accepted description writes back to TOML that reads back to the same
//! description; the block it describes powers up, identifies itself with an IDENTITY that
//! survives the wire, configures and streams well-formed SAMPLES.

use strapcal_drivers::mock::device::Reply;
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::{Request, Response};

use super::wire::check_response;

/// Checks that `reply` is a response that validates and decodes back from its frame.
fn sent(reply: Reply) -> Response {
    let Reply::Send(response) = reply else {
        panic!("a healthy simulated block stays silent");
    };
    check_response(&response);
    response
}

/// Runs one input; panics on a broken invariant.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(spec) = BlockSpec::from_toml(text) else {
        return;
    };
    let written = spec.to_toml();
    let again = BlockSpec::from_toml(&written)
        .unwrap_or_else(|e| panic!("written description {written:?} is refused: {e}"));
    assert_eq!(again.to_toml(), written, "TOML round trip");

    if spec.faults != Default::default() {
        return; // Faults make the block misbehave on purpose.
    }
    let rate_hz = spec.adc.max_sample_rate_hz.min(1000);
    let channels = spec.channels.len();
    let mut device = SimDevice::new(spec);
    let Response::Identity(identity) = sent(device.handle(Request::Identify)) else {
        panic!("IDENTIFY is answered with IDENTITY");
    };
    assert_eq!(usize::from(identity.channel_count), channels);
    let mask = if channels >= 32 {
        u32::MAX
    } else {
        (1 << channels) - 1
    };
    let configured = sent(device.handle(Request::Configure {
        sample_rate_hz: rate_hz,
        channel_mask: mask,
    }));
    if rate_hz == 0 {
        return;
    }
    assert!(matches!(configured, Response::Ack { .. }), "{configured:?}");
    sent(device.handle(Request::StartStream));
    for _ in 0..4 {
        let sample = device.next_sample().expect("a streaming block samples");
        assert_eq!(sample.codes.len(), channels);
        sent(Reply::Send(Response::Samples(sample)));
    }
}
