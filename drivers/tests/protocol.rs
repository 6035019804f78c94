//! Protocol v1 message-level tests: round trips of every message (edge values included),
//! strict decoding with the right NACK codes, IDENTITY rules, and no panics on any payload.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use strapcal_drivers::protocol::{
    DeviceDecoder, HostDecoder, MAX_PAYLOAD_LEN, MessageError, NackCode, PROTOCOL_VERSION, Request,
    Response, encode_frame, msg,
};
use strapcal_drivers::{
    ChannelCoefficients, Identity, InputSource, LinkStats, Sample, SerialNumber,
};

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn payload_of(encode: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut payload = Vec::new();
    encode(&mut payload);
    payload
}

fn identity(channels: usize, serial: &str) -> Identity {
    Identity {
        protocol_version: PROTOCOL_VERSION,
        serial: SerialNumber::parse(serial).unwrap(),
        firmware_version: "1.4.2+g3fa9c0 (µ-build)".to_owned(),
        channel_count: channels as u8,
        adc_bits: 24,
        adc_full_scale_v: 2.5,
        max_sample_rate_hz: 2000,
        channel_names: (0..channels)
            .map(|i| format!("ch{i:02}-sensor_name.x"))
            .collect(),
        capabilities: vec![1, 2],
    }
}

fn coefficients(n: usize) -> Vec<ChannelCoefficients> {
    (0..n)
        .map(|i| ChannelCoefficients {
            offset_v: -1.5e-3 * i as f64,
            gain: 1.0 + 1e-4 * i as f64,
        })
        .collect()
}

fn all_requests() -> Vec<Request> {
    vec![
        Request::Identify,
        Request::Configure {
            sample_rate_hz: 1000,
            channel_mask: 0x3F,
        },
        Request::Configure {
            sample_rate_hz: u32::MAX,
            channel_mask: u32::MAX,
        },
        Request::Configure {
            sample_rate_hz: 0,
            channel_mask: 0,
        },
        Request::SetInput {
            channel_mask: 0x0000_0007,
            input: InputSource::Sensor,
        },
        Request::SetInput {
            channel_mask: 0x8000_0000,
            input: InputSource::Zero,
        },
        Request::SetInput {
            channel_mask: u32::MAX,
            input: InputSource::Reference,
        },
        Request::StartStream,
        Request::StopStream,
        Request::WriteCoefficients(vec![]),
        Request::WriteCoefficients(coefficients(6)),
        Request::WriteCoefficients(coefficients(32)),
        Request::WriteCoefficients(vec![ChannelCoefficients {
            offset_v: f64::MAX,
            gain: -0.0,
        }]),
        Request::WriteCoefficients(vec![ChannelCoefficients {
            offset_v: f64::MIN_POSITIVE,
            gain: 5e-324,
        }]),
        Request::ReadCoefficients,
    ]
}

fn all_responses() -> Vec<Response> {
    let mut wide = identity(32, &"S".repeat(SerialNumber::MAX_LEN));
    wide.firmware_version = "é".repeat(40);
    let mut empty = identity(0, "A");
    empty.firmware_version.clear();
    empty.adc_bits = 2;
    empty.max_sample_rate_hz = 1;
    empty.adc_full_scale_v = f64::MIN_POSITIVE;
    let mut odd = identity(1, "0");
    odd.protocol_version = 0xFF;
    odd.capabilities.clear();
    odd.adc_bits = 32;
    odd.channel_names = vec![" ~".to_owned()];
    let mut responses = vec![
        Response::Ack {
            request: msg::CONFIGURE,
        },
        Response::Ack { request: 0xFF },
        Response::Identity(identity(6, "SB-2026_001.a")),
        Response::Identity(wide),
        Response::Identity(empty),
        Response::Identity(odd),
        Response::Samples(Sample {
            sequence: 0,
            timestamp_us: 0,
            codes: vec![],
        }),
        Response::Samples(Sample {
            sequence: u32::MAX,
            timestamp_us: u64::MAX,
            codes: vec![i32::MIN, -1, 0, 1, i32::MAX],
        }),
        Response::Samples(Sample {
            sequence: 7,
            timestamp_us: 123_456,
            codes: (0..32).map(|i| -8_388_608 + i * 524_287).collect(),
        }),
        Response::Coefficients(vec![]),
        Response::Coefficients(coefficients(6)),
        Response::Coefficients(coefficients(32)),
    ];
    for code in 0..=255u8 {
        responses.push(Response::Nack {
            request: code,
            code: NackCode::from_code(code),
        });
    }
    responses
}

#[test]
fn every_request_round_trips() {
    for request in all_requests() {
        assert_eq!(request.validate(), Ok(()), "{request:?}");
        let payload = payload_of(|p| request.encode(p));
        assert_eq!(payload[0], request.message_type());
        assert!(payload.len() <= MAX_PAYLOAD_LEN);
        assert_eq!(Request::decode(&payload), Ok(request.clone()));
        let mut decoder = DeviceDecoder::new();
        let mut out = Vec::new();
        decoder.push(&request.to_frame(), &mut out);
        assert_eq!(out, vec![Ok(request)]);
    }
}

#[test]
fn every_response_round_trips() {
    for response in all_responses() {
        assert_eq!(response.validate(), Ok(()), "{response:?}");
        let payload = payload_of(|p| response.encode(p));
        assert_eq!(payload[0], response.message_type());
        assert!(payload.len() <= MAX_PAYLOAD_LEN, "{} bytes", payload.len());
        assert_eq!(Response::decode(&payload), Ok(response.clone()));
        let mut frame = Vec::new();
        response.write_frame(&mut frame);
        assert_eq!(frame, response.to_frame());
        let mut decoder = HostDecoder::new();
        let mut out = Vec::new();
        decoder.push(&frame, &mut out);
        assert_eq!(out, vec![response]);
        assert_eq!(
            decoder.stats(),
            LinkStats {
                frames_ok: 1,
                ..LinkStats::default()
            }
        );
    }
}

#[test]
fn nack_codes_round_trip_and_describe_themselves() {
    for code in 0..=255u8 {
        let nack = NackCode::from_code(code);
        assert_eq!(nack.code(), code);
        assert_eq!(matches!(nack, NackCode::Other(_)), !(1..=8).contains(&code));
        assert!(!nack.description().is_empty());
    }
    // The §5 names (docs/protocol.md), not the Rust variant names.
    let names: Vec<String> = (1..=8)
        .map(|c| NackCode::from_code(c).to_string())
        .collect();
    assert_eq!(
        names,
        [
            "unknown message (NACK code 1)",
            "bad length (NACK code 2)",
            "bad parameter (NACK code 3)",
            "busy (NACK code 4)",
            "NVM failure (NACK code 5)",
            "not configured (NACK code 6)",
            "bad image (NACK code 7)",
            "no model (NACK code 8)",
        ]
    );
    assert_eq!(NackCode::Other(99).to_string(), "unknown NACK code 99");
}

#[test]
fn every_strict_prefix_and_every_extension_is_rejected() {
    let payloads: Vec<Vec<u8>> = all_requests()
        .iter()
        .map(|r| payload_of(|p| r.encode(p)))
        .collect();
    for payload in payloads {
        for len in 0..payload.len() {
            assert!(
                Request::decode(&payload[..len]).is_err(),
                "prefix {len} of {}",
                hex(&payload)
            );
        }
        let mut longer = payload.clone();
        longer.push(0);
        assert_eq!(
            Request::decode(&longer).map_err(|e| e.code),
            Err(NackCode::BadLength),
            "{}",
            hex(&longer)
        );
    }
    for response in all_responses() {
        let payload = payload_of(|p| response.encode(p));
        for len in 0..payload.len() {
            // A SAMPLES prefix of 12 + 4·n body bytes is itself a valid SAMPLES with fewer codes.
            let is_shorter_samples =
                matches!(response, Response::Samples(_)) && len >= 13 && (len - 13) % 4 == 0;
            assert_eq!(
                Response::decode(&payload[..len]).is_ok(),
                is_shorter_samples,
                "prefix {len} of {response:?}"
            );
        }
        let mut longer = payload.clone();
        longer.extend_from_slice(&[0; 4]);
        let expect_ok = matches!(response, Response::Samples(ref s) if s.codes.len() < 32);
        assert_eq!(
            Response::decode(&longer).is_ok(),
            expect_ok,
            "{response:?} + 4 bytes"
        );
    }
}

fn error(payload: &[u8], request: bool) -> MessageError {
    let result = if request {
        Request::decode(payload).map(|_| ())
    } else {
        Response::decode(payload).map(|_| ())
    };
    result.expect_err("should not decode")
}

#[test]
fn decoding_errors_name_type_and_nack_code() {
    let e = error(&[], true);
    assert_eq!((e.message_type, e.code), (0, NackCode::BadLength));
    assert_eq!(error(&[0x0D], true).code, NackCode::UnknownMessage);
    assert_eq!(error(&[msg::ACK, 1], true).code, NackCode::UnknownMessage);
    assert_eq!(
        error(&[msg::IDENTIFY], false).code,
        NackCode::UnknownMessage
    );
    assert_eq!(
        error(&[msg::SET_INPUT, 1, 0, 0, 0, 3], true).code,
        NackCode::BadParameter
    );
    assert_eq!(
        error(&[msg::WRITE_COEFFICIENTS, 1, 0], true).code,
        NackCode::BadLength
    );
    let e = error(&[msg::CONFIGURE, 1, 2, 3], true);
    assert_eq!(
        e.to_nack(),
        Response::Nack {
            request: msg::CONFIGURE,
            code: NackCode::BadLength
        }
    );
    assert!(
        e.to_string().starts_with("malformed message type 0x02: "),
        "{e}"
    );

    let nan = Request::WriteCoefficients(vec![ChannelCoefficients {
        offset_v: f64::NAN,
        gain: 1.0,
    }]);
    assert_eq!(
        nan.validate().map_err(|e| e.code),
        Err(NackCode::BadParameter)
    );
    assert_eq!(
        error(&payload_of(|p| nan.encode(p)), true).code,
        NackCode::BadParameter
    );
    let too_many = Request::WriteCoefficients(coefficients(33));
    assert!(too_many.validate().is_err());
    assert_eq!(
        error(&payload_of(|p| too_many.encode(p)), true).code,
        NackCode::BadParameter
    );
    // The board reports NVM content as it is: non-finite values in COEFFICIENTS decode.
    let nvm = Response::Coefficients(vec![ChannelCoefficients {
        offset_v: f64::INFINITY,
        gain: 1.0,
    }]);
    assert_eq!(Response::decode(&payload_of(|p| nvm.encode(p))), Ok(nvm));
    let samples_33 = Response::Samples(Sample {
        sequence: 0,
        timestamp_us: 0,
        codes: vec![0; 33],
    });
    assert!(samples_33.validate().is_err());
    assert_eq!(
        error(&payload_of(|p| samples_33.encode(p)), false).code,
        NackCode::BadParameter
    );
}

/// An encoded IDENTITY whose serial field is `serial` (any bytes, any length).
fn identity_payload_with_serial(serial: &[u8]) -> Vec<u8> {
    let payload = payload_of(|p| Response::Identity(identity(2, "X")).encode(p));
    // payload: type, version, serial len (1), 'X', rest...
    let mut spliced = vec![payload[0], payload[1], serial.len() as u8];
    spliced.extend_from_slice(serial);
    spliced.extend_from_slice(&payload[4..]);
    spliced
}

#[test]
fn identity_rules_are_enforced_on_decode() {
    assert!(Response::decode(&identity_payload_with_serial(b"SB-01")).is_ok());
    for bad_serial in [&b"SB 01"[..], b"SB/01", b"\xC3\xA9", b"SB\x0001"] {
        let e = error(&identity_payload_with_serial(bad_serial), false);
        assert_eq!(
            (e.message_type, e.code),
            (msg::IDENTITY, NackCode::BadParameter),
            "{e}"
        );
    }
    assert_eq!(
        error(&identity_payload_with_serial(b""), false).code,
        NackCode::BadParameter
    );
    let mut long = identity(1, "A");
    long.serial = SerialNumber::parse(&"x".repeat(64)).unwrap();
    let mut payload = payload_of(|p| Response::Identity(long).encode(p));
    payload[2] = 65; // claim a 65-character serial: swallows the next byte
    payload.insert(3, b'x');
    assert!(Response::decode(&payload).is_err());

    type Mutation = Box<dyn Fn(&mut Identity)>;
    let cases: Vec<(&str, Mutation)> = vec![
        ("33 channels", Box::new(|id| *id = identity(33, "A"))),
        ("name count", Box::new(|id| id.channel_count = 3)),
        ("empty name", Box::new(|id| id.channel_names[0].clear())),
        (
            "non-ASCII name",
            Box::new(|id| id.channel_names[1] = "gyro-µ".to_owned()),
        ),
        (
            "control char",
            Box::new(|id| id.channel_names[1] = "a\tb".to_owned()),
        ),
        ("adc_bits 1", Box::new(|id| id.adc_bits = 1)),
        ("adc_bits 33", Box::new(|id| id.adc_bits = 33)),
        ("full scale 0", Box::new(|id| id.adc_full_scale_v = 0.0)),
        (
            "full scale NaN",
            Box::new(|id| id.adc_full_scale_v = f64::NAN),
        ),
        ("rate 0", Box::new(|id| id.max_sample_rate_hz = 0)),
        (
            "too long",
            Box::new(|id| {
                id.channel_count = 6;
                id.channel_names = vec!["n".repeat(200); 6];
            }),
        ),
        (
            "firmware 256",
            Box::new(|id| id.firmware_version = "v".repeat(256)),
        ),
    ];
    for (what, mutate) in cases {
        let mut id = identity(2, "SB-7");
        mutate(&mut id);
        let response = Response::Identity(id);
        assert!(response.validate().is_err(), "{what} passes validate");
        // Either the receiver rejects it, or (for values cut to fit) it reads something else.
        let payload = payload_of(|p| response.encode(p));
        assert_ne!(
            Response::decode(&payload),
            Ok(response),
            "{what} survives the wire"
        );
    }
}

#[test]
fn random_payloads_never_panic() {
    let mut rng = StdRng::seed_from_u64(0x5EED);
    let valid: Vec<Vec<u8>> = all_responses()
        .iter()
        .map(|r| payload_of(|p| r.encode(p)))
        .collect();
    for i in 0..20_000 {
        let mut payload = if i % 2 == 0 {
            (0..rng.random_range(0..300))
                .map(|_| rng.random::<u8>())
                .collect::<Vec<u8>>()
        } else {
            valid[rng.random_range(0..valid.len())].clone()
        };
        if !payload.is_empty() && i % 2 == 1 {
            let at = rng.random_range(0..payload.len());
            payload[at] = rng.random();
            payload.truncate(rng.random_range(0..=payload.len()));
        }
        let _ = Request::decode(&payload);
        let _ = Response::decode(&payload);
        let mut frame = Vec::new();
        encode_frame(&payload, &mut frame);
        HostDecoder::new().push(&frame, &mut Vec::new());
        DeviceDecoder::new().push(&frame, &mut Vec::new());
    }
}
