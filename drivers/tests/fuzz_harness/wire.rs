//! A check shared by the fuzz bodies that produce board responses (`device_decoder`,
//! `block_toml`): the response is well formed and survives the wire.
//!
//! Fuzz targets include it next to their body as the crate's `wire` module; the replay
//! test has it as `fuzz_harness::wire`; bodies reach it as `super::wire` either way.

use strapcal_drivers::protocol::{HostDecoder, Response};

/// Panics unless `response` validates and decodes back from its own frame unchanged.
pub fn check_response(response: &Response) {
    assert!(
        response.validate().is_ok(),
        "{response:?} does not validate"
    );
    let mut host = HostDecoder::new();
    let mut back = Vec::new();
    host.push(&response.to_frame(), &mut back);
    assert_eq!(
        back.as_slice(),
        std::slice::from_ref(response),
        "response round trip"
    );
}
