//! The host driver against the simulated firmware: in-process, and over a real pty.

use std::time::Duration;

use strapcal_drivers::mock::{self, BlockSpec, Pacing, PtyBoardServer, SimBoard, SimDevice};
use strapcal_drivers::transport::{LinkSettings, SerialSettings, open_serial};
use strapcal_drivers::{Board, ChannelCoefficients, ErrorKind, InputSource, SerialNumber};

fn spec(seed: u64) -> BlockSpec {
    BlockSpec::random(seed, SerialNumber::parse(&format!("DRV-{seed}")).unwrap())
}

/// Reads samples until the board fails; returns the error.
async fn read_until_error(
    board: &mut dyn Board,
    samples: &mut Vec<strapcal_drivers::Sample>,
) -> strapcal_drivers::Error {
    loop {
        if let Err(e) = board.read_samples(samples, 64).await {
            return e;
        }
    }
}

fn quick() -> LinkSettings {
    LinkSettings {
        answer_timeout: Duration::from_millis(200),
        sample_timeout: Duration::from_millis(300),
        retries: 1,
    }
}

async fn exercise(board: &mut dyn Board, spec: &BlockSpec) {
    let identity = board.identify().await.unwrap();
    assert_eq!(identity.serial, spec.serial);
    assert_eq!(
        identity.channel_names,
        ["ax", "ay", "az", "gx", "gy", "gz", "t1", "t2"]
    );
    assert_eq!((identity.adc_bits, identity.channel_count), (24, 8));

    let err = board.start_stream().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Nack, "{err}");
    assert!(err.to_string().contains("START_STREAM"), "{err}");
    let err = board.configure(1_000_000, 0xFF).await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Nack, "{err}");

    board.configure(2000, 0b101).await.unwrap();
    board.set_input(0b101, InputSource::Zero).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    while samples.len() < 5000 {
        let room = 5000 - samples.len();
        board.read_samples(&mut samples, room).await.unwrap();
    }
    board.stop_stream().await.unwrap();
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(s.sequence, i as u32);
        assert_eq!(s.codes.len(), 2, "two channels enabled");
    }
    let dt: Vec<u64> = samples
        .windows(2)
        .map(|w| w[1].timestamp_us - w[0].timestamp_us)
        .collect();
    assert!(dt.iter().all(|&d| d == 500), "2 kHz → 500 µs steps");
    // Zero input: the codes sit at the channel's ADC offset (1 mV at most, 1.22 µV per code).
    let volts_per_code = identity.volts_per_code();
    let mean_v = samples
        .iter()
        .map(|s| f64::from(s.codes[0]) * volts_per_code)
        .sum::<f64>()
        / 5000.0;
    assert!(
        (mean_v - spec.channels[0].adc_offset_v).abs() < 5e-6,
        "{mean_v}"
    );

    // A second stream restarts the sequence at 0.
    board.start_stream().await.unwrap();
    let mut again = Vec::new();
    board.read_samples(&mut again, 1).await.unwrap();
    assert_eq!(again[0].sequence, 0);
    board.stop_stream().await.unwrap();

    assert!(
        board.read_coefficients().await.unwrap().is_empty(),
        "NVM starts empty"
    );
    let table: Vec<_> = (0..8)
        .map(|i| ChannelCoefficients {
            offset_v: i as f64 * 1e-4,
            gain: 1.0 + i as f64 * 1e-5,
        })
        .collect();
    board.write_coefficients(&table).await.unwrap();
    assert_eq!(board.read_coefficients().await.unwrap(), table);
    let err = board.write_coefficients(&table[..3]).await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Nack, "one entry per channel: {err}");
    assert!(!board.link_stats().has_errors(), "{:?}", board.link_stats());
}

#[tokio::test]
async fn in_process_protocol_board_behaves_like_the_datasheet() {
    let spec = spec(1);
    let mut board = mock::in_process(SimDevice::new(spec.clone()), quick());
    exercise(&mut board, &spec).await;
}

#[tokio::test]
async fn direct_sim_board_behaves_the_same() {
    let spec = spec(2);
    let mut board = SimBoard::new(SimDevice::new(spec.clone()));
    exercise(&mut board, &spec).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_board_through_serialport_behaves_the_same() {
    let spec = spec(3);
    let server = PtyBoardServer::start(SimDevice::new(spec.clone()), Pacing::Simulated).unwrap();
    assert!(server.path().starts_with("/dev/pts/"), "{}", server.path());
    let mut board = open_serial(server.path(), &SerialSettings::default(), quick()).unwrap();
    assert_eq!(board.describe(), format!("serial:{}", server.path()));
    exercise(&mut board, &spec).await;
}

#[tokio::test]
async fn silent_board_is_a_timeout_and_unplugged_board_is_a_disconnect() {
    let mut silent = spec(4);
    silent.faults.silent_after_samples = Some(100);
    let mut board = mock::in_process(SimDevice::new(silent), quick());
    board.configure(1000, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    let err = read_until_error(&mut board, &mut samples).await;
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(samples.len() >= 100, "samples before the fault arrive");
    let err = board.stop_stream().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout);
    assert!(
        err.to_string()
            .contains("did not answer STOP_STREAM (2 attempts"),
        "{err}"
    );

    let mut unplugged = spec(5);
    unplugged.faults.unplug_after_samples = Some(100);
    let mut board = mock::in_process(SimDevice::new(unplugged), quick());
    board.configure(1000, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();
    let err = read_until_error(&mut board, &mut samples).await;
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
    assert_eq!(
        board.identify().await.unwrap_err().kind(),
        ErrorKind::Disconnected
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unplugged_pty_board_is_a_disconnect_on_the_serial_path() {
    let mut unplugged = spec(6);
    unplugged.faults.unplug_after_samples = Some(500);
    let server = PtyBoardServer::start(SimDevice::new(unplugged), Pacing::Simulated).unwrap();
    let mut board = open_serial(server.path(), &SerialSettings::default(), quick()).unwrap();
    board.configure(1000, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    let err = read_until_error(&mut board, &mut samples).await;
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
}

#[tokio::test]
async fn garbage_on_the_line_is_counted_and_never_decoded_as_samples() {
    // The host side decodes whatever arrives: feed it a real stream with noise in between.
    use strapcal_drivers::protocol::{HostDecoder, Request, Response};
    let mut device = SimDevice::new(spec(7));
    let _ = device.handle(Request::Configure {
        sample_rate_hz: 1000,
        channel_mask: 0xFF,
    });
    let _ = device.handle(Request::StartStream);
    let mut bytes = Vec::new();
    let mut sent = Vec::new();
    for i in 0..200 {
        let sample = device.next_sample().unwrap();
        Response::Samples(sample.clone()).write_frame(&mut bytes);
        sent.push(sample);
        if i % 10 == 0 {
            bytes.extend_from_slice(&[0x13, 0x37, 0x00, 0xFF, 0x01, 0x00]);
        }
    }
    let mut decoder = HostDecoder::new();
    let mut out = Vec::new();
    decoder.push(&bytes, &mut out);
    let got: Vec<_> = out
        .into_iter()
        .filter_map(|r| {
            if let Response::Samples(s) = r {
                Some(s)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(got, sent);
    let stats = decoder.stats();
    assert_eq!(stats.crc_errors + stats.framing_errors, 40, "{stats:?}");
    assert_eq!(stats.lost_samples, 0);
}
