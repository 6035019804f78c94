//! Replays the committed fuzz corpora of the driver parsers (`fuzz/corpus/<target>/`)
//! through the same bodies the libFuzzer targets run (`fuzz_harness/`), on stable.
//!
//! Every corpus directory must exist and hold at least one input, so a missing or emptied
//! corpus fails here instead of passing silently. See docs/reliability.md.

mod fuzz_harness;

use fuzz_harness::{
    block_toml, device_decoder, frame, host_decoder, nvm_image, positioner, sdo, slcan, tpdo,
};

#[path = "../../fuzz/replay.rs"]
mod replay;

/// Replays `fuzz/corpus/<target>/` through `body`.
fn replay(target: &str, body: fn(&[u8])) {
    replay::replay(
        std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")),
        target,
        body,
    );
}

#[test]
fn nvm_image_corpus() {
    replay("nvm_image", nvm_image::run);
}

#[test]
fn frame_decoder_corpus() {
    replay("frame_decoder", frame::run);
}

#[test]
fn host_decoder_corpus() {
    replay("host_decoder", host_decoder::run);
}

#[test]
fn device_decoder_corpus() {
    replay("device_decoder", device_decoder::run);
}

#[test]
fn slcan_codec_corpus() {
    replay("slcan_codec", slcan::run);
}

#[test]
fn sdo_client_corpus() {
    replay("sdo_client", sdo::client);
}

#[test]
fn sdo_server_corpus() {
    replay("sdo_server", sdo::server);
}

#[test]
fn tpdo_decode_corpus() {
    replay("tpdo_decode", tpdo::run);
}

#[test]
fn positioner_host_corpus() {
    replay("positioner_host", positioner::host);
}

#[test]
fn positioner_device_corpus() {
    replay("positioner_device", positioner::device);
}

#[test]
fn block_toml_corpus() {
    replay("block_toml", block_toml::run);
}

/// Values of every length up to two full segments past the expedited limit survive a
/// download and an upload through the real client and server.
#[test]
fn sdo_round_trip_every_short_length() {
    let value: Vec<u8> = (0..=255u8).collect();
    for len in 0..=20 {
        sdo::round_trip(&value[..len]);
    }
    sdo::round_trip(&[0xA5; 4096]);
}
