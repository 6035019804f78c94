//! Protocol v1 golden tests: the CRC check value, the worked examples of
//! `docs/protocol.md` (payload, CRC and frame bytes as the doc prints them), and the golden
//! capture `tests/captures/session_v1.hex` with its expected decode.

use strapcal_drivers::protocol::{
    FrameDecoder, HostDecoder, MAX_PAYLOAD_LEN, NackCode, Request, Response, crc16, encode_frame,
    msg,
};
use strapcal_drivers::{Identity, LinkStats, Sample, SerialNumber};

const DOC: &str = include_str!("../../docs/protocol.md");
const CAPTURE: &str = include_str!("captures/session_v1.hex");

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Hex text → bytes; `#` starts a comment that runs to the end of the line.
fn unhex(text: &str) -> Vec<u8> {
    text.lines()
        .map(|line| line.split('#').next().unwrap_or(""))
        .flat_map(str::split_whitespace)
        .map(|byte| u8::from_str_radix(byte, 16).expect("hex byte"))
        .collect()
}

fn payload_of(encode: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut payload = Vec::new();
    encode(&mut payload);
    payload
}

#[test]
fn crc_check_value_is_ccitt_false() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
    assert!(DOC.contains("0x29B1"));
}

/// The worked examples of `docs/protocol.md`: payload, CRC bytes and frame, as the doc writes them.
#[test]
fn docs_worked_examples_match_the_encoder() {
    let examples = [
        payload_of(|p| {
            Request::Configure {
                sample_rate_hz: 1000,
                channel_mask: 0x3F,
            }
            .encode(p)
        }),
        payload_of(|p| {
            Response::Ack {
                request: msg::START_STREAM,
            }
            .encode(p)
        }),
        payload_of(|p| {
            Response::Samples(Sample {
                sequence: 1,
                timestamp_us: 1000,
                codes: vec![1, -2],
            })
            .encode(p)
        }),
    ];
    for payload in examples {
        let mut frame = Vec::new();
        encode_frame(&payload, &mut frame);
        for text in [
            format!("payload: {}", hex(&payload)),
            format!("crc:     {}", hex(&crc16(&payload).to_le_bytes())),
            format!("frame:   {}", hex(&frame)),
        ] {
            assert!(DOC.contains(&text), "docs/protocol.md lacks `{text}`");
        }
        let mut decoder = FrameDecoder::new(MAX_PAYLOAD_LEN);
        let mut got = Vec::new();
        decoder.push(&frame, &mut |p| got.push(p.to_vec()));
        assert_eq!(got, vec![payload]);
    }
}

fn capture_expected() -> Vec<Response> {
    let identity = Identity {
        protocol_version: 1,
        serial: SerialNumber::parse("SB-2026-0042").unwrap(),
        firmware_version: "sim-1.0.0".to_owned(),
        channel_count: 6,
        adc_bits: 24,
        adc_full_scale_v: 2.5,
        max_sample_rate_hz: 2000,
        channel_names: ["ax", "ay", "az", "gx", "gy", "gz"]
            .map(str::to_owned)
            .to_vec(),
        capabilities: Vec::new(),
    };
    let mut responses = vec![
        Response::Identity(identity),
        Response::Ack {
            request: msg::CONFIGURE,
        },
        Response::Ack {
            request: msg::START_STREAM,
        },
    ];
    for sequence in 0..3u32 {
        let codes = vec![
            12_345 + sequence as i32,
            -23_456,
            4_194_304,
            0,
            -1,
            -8_388_608,
        ];
        responses.push(Response::Samples(Sample {
            sequence,
            timestamp_us: 5_000_000 + 1000 * u64::from(sequence),
            codes,
        }));
    }
    responses.push(Response::Nack {
        request: msg::CONFIGURE,
        code: NackCode::Busy,
    });
    responses.push(Response::Ack {
        request: msg::STOP_STREAM,
    });
    responses
}

/// Writes `tests/captures/session_v1.hex` from [`capture_expected`]; run with `--ignored` only
/// if the protocol changes on purpose.
#[test]
#[ignore = "regenerates the golden capture"]
fn regenerate_capture() {
    let mut text = String::from(
        "# strapcal protocol v1 golden capture: board -> host bytes, one frame per line.\n\
         # Synthesized by strapcal-drivers' encoder (not recorded from hardware); decoded by\n\
         # tests/protocol_golden.rs::golden_capture_decodes. A host sent IDENTIFY, CONFIGURE(1000 Hz, 0x3F),\n\
         # START_STREAM, CONFIGURE (refused while streaming), STOP_STREAM.\n",
    );
    for response in capture_expected() {
        let label = format!("{response:?}");
        text.push_str(&format!(
            "# {}\n{}\n",
            label.chars().take(110).collect::<String>().trim_end(),
            hex(&response.to_frame())
        ));
    }
    std::fs::write(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/captures/session_v1.hex"),
        text,
    )
    .unwrap();
}

#[test]
fn golden_capture_decodes() {
    let bytes = unhex(CAPTURE);
    let mut decoder = HostDecoder::new();
    decoder.expect_stream_start();
    let mut out = Vec::new();
    decoder.push(&bytes, &mut out);
    assert_eq!(out, capture_expected());
    assert_eq!(
        decoder.stats(),
        LinkStats {
            frames_ok: 8,
            ..LinkStats::default()
        }
    );
    // And the encoder still produces exactly these bytes.
    let reencoded: Vec<u8> = capture_expected()
        .iter()
        .flat_map(Response::to_frame)
        .collect();
    assert_eq!(hex(&reencoded), hex(&bytes));
}
