//! Boards in unknown states and protocol strictness (issue #9): a board left streaming or
//! mid-NVM-write, a board of another protocol version, a malformed IDENTITY, NACK codes in
//! words, the leading 0x00; over the in-process pipe (through a recording tap), a real pty
//! and CAN.

use std::io::Write;
use std::time::Duration;

use strapcal_drivers::can::{CanSettings, open_bus};
use strapcal_drivers::mock::tap::{Rewrite, tapped_in_process};
use strapcal_drivers::mock::{
    self, BlockSpec, Pacing, PtyBoardServer, SimBoard, SimDevice, SlcanBlockServer,
};
use strapcal_drivers::protocol::{Request, msg};
use strapcal_drivers::transport::{LinkSettings, SerialSettings, open_serial};
use strapcal_drivers::{Board, ChannelCoefficients, ErrorKind, InputSource, SerialNumber};

fn spec(seed: u64) -> BlockSpec {
    BlockSpec::random(seed, SerialNumber::parse(&format!("ST-{seed}")).unwrap())
}

fn streaming_spec(seed: u64) -> BlockSpec {
    let mut spec = spec(seed);
    spec.faults.already_streaming = true;
    spec
}

fn quick() -> LinkSettings {
    LinkSettings {
        answer_timeout: Duration::from_millis(200),
        sample_timeout: Duration::from_millis(500),
        retries: 1,
    }
}

fn keep_all() -> Rewrite {
    Box::new(|_| true)
}

/// After a reset the board takes a configuration and streams from sequence 0.
async fn configure_and_stream(board: &mut dyn Board) {
    board.configure(1000, 0b11).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    board.read_samples(&mut samples, 1).await.unwrap();
    assert_eq!(samples[0].sequence, 0, "a fresh stream");
    assert_eq!(samples[0].codes.len(), 2, "the new channel mask");
    board.stop_stream().await.unwrap();
}

#[tokio::test]
async fn a_board_left_streaming_is_stopped_and_its_inputs_switched_to_sensor() {
    // Without the reset the board refuses CONFIGURE as busy (what the station did on main).
    let mut board = mock::in_process(SimDevice::new(streaming_spec(1)), quick());
    board.identify().await.unwrap();
    let err = board.configure(1000, 0b11).await.unwrap_err();
    assert!(err.to_string().contains("refused CONFIGURE: busy"), "{err}");

    let mut board = mock::in_process(SimDevice::new(streaming_spec(1)), quick());
    let identity = board.identify().await.unwrap();
    board
        .reset_to_known_state(identity.all_channels_mask())
        .await
        .unwrap();
    configure_and_stream(&mut board).await;

    let mut direct = SimBoard::new(SimDevice::new(streaming_spec(2)));
    assert_eq!(direct.device().input(0), Some(InputSource::Reference));
    direct.reset_to_known_state(0xFF).await.unwrap();
    for channel in 0..8 {
        assert_eq!(direct.device().input(channel), Some(InputSource::Sensor));
    }
    configure_and_stream(&mut direct).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_board_left_streaming_is_reset_over_a_pty_and_over_can() {
    let server =
        PtyBoardServer::start(SimDevice::new(streaming_spec(3)), Pacing::RealTime).unwrap();
    let mut board = open_serial(server.path(), &SerialSettings::default(), quick()).unwrap();
    let identity = board.identify().await.unwrap();
    board
        .reset_to_known_state(identity.all_channels_mask())
        .await
        .unwrap();
    configure_and_stream(&mut board).await;

    let mut can =
        mock::can_in_process(SimDevice::new(streaming_spec(4)), 1, CanSettings::default())
            .await
            .unwrap();
    let identity = can.identify().await.unwrap();
    let err = can.configure(1000, 0b11).await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Nack, "busy without the reset: {err}");
    can.reset_to_known_state(identity.all_channels_mask())
        .await
        .unwrap();
    configure_and_stream(&mut can).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_board_finishing_an_nvm_write_is_waited_for_within_the_protocol_timing() {
    // The previous host sent WRITE_COEFFICIENTS and vanished; the board takes 450 ms to write
    // (docs/protocol.md §6.3 allows 500) and answers what came meanwhile afterwards. The new
    // host uses the shortest timeout §6.3 allows (200 ms) and no retries: its first request
    // must still wait the WRITE_COEFFICIENTS allowance.
    let mut busy = spec(5);
    busy.faults.nvm_write_ms = Some(450);
    let server = PtyBoardServer::start(SimDevice::new(busy), Pacing::Simulated).unwrap();
    let table: Vec<_> = (0..8)
        .map(|i| ChannelCoefficients {
            offset_v: f64::from(i) * 1e-4,
            gain: 1.0 + f64::from(i) * 1e-5,
        })
        .collect();
    {
        let mut vanishing = serialport::new(server.path(), 921_600).open().unwrap();
        vanishing
            .write_all(&Request::WriteCoefficients(table.clone()).to_frame())
            .unwrap();
        vanishing.flush().unwrap();
        // The host vanishes at once: the request may still be in the pty when the next host
        // opens the port, and opening must not discard it.
    }
    let strict = LinkSettings {
        retries: 0,
        ..quick()
    };
    let mut board = open_serial(server.path(), &SerialSettings::default(), strict).unwrap();
    let identity = board.identify().await.unwrap();
    board
        .reset_to_known_state(identity.all_channels_mask())
        .await
        .unwrap();
    assert_eq!(
        board.read_coefficients().await.unwrap(),
        table,
        "the write the vanished host started is complete, nothing lost"
    );
}

#[tokio::test]
async fn the_first_request_is_preceded_by_one_zero_byte() {
    let (mut board, tap) = tapped_in_process(SimDevice::new(spec(6)), quick(), keep_all());
    board.identify().await.unwrap();
    board.configure(1000, 1).await.unwrap();
    let bytes = tap.host_bytes();
    let mut expected = vec![0x00];
    expected.extend(Request::Identify.to_frame());
    expected.extend(
        Request::Configure {
            sample_rate_hz: 1000,
            channel_mask: 1,
        }
        .to_frame(),
    );
    assert_eq!(bytes, expected, "0x00 once, before the first request only");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pty_peer_sees_the_zero_byte_first() {
    use serialport::SerialPort;
    use std::io::Read;
    let (mut master, slave) = serialport::TTYPort::pair().unwrap();
    master.set_timeout(Duration::from_secs(5)).unwrap();
    let path = slave.name().unwrap();
    let reader = std::thread::spawn(move || {
        let mut first = [0u8; 2];
        master.read_exact(&mut first).map(|()| first)
    });
    let mut board = open_serial(&path, &SerialSettings::default(), quick()).unwrap();
    let _ = board.identify().await; // nobody answers: only the bytes matter
    let first = reader.join().unwrap().unwrap();
    assert_eq!(first[0], 0x00, "{first:02x?}");
    assert_ne!(
        first[1], 0x00,
        "one zero, then the IDENTIFY frame: {first:02x?}"
    );
    drop(slave);
}

/// Rewrites the IDENTITY payload with `f`.
fn on_identity(f: fn(&mut Vec<u8>)) -> Rewrite {
    Box::new(move |payload| {
        if payload.first() == Some(&msg::IDENTITY) {
            f(payload);
        }
        true
    })
}

/// A v1 board's IDENTITY (no capability list), for the rewrites below.
fn v1_spec(seed: u64) -> BlockSpec {
    let mut spec = spec(seed);
    spec.protocol_version = 1;
    spec
}

#[tokio::test]
async fn a_board_of_protocol_version_3_is_refused_after_identify() {
    let (mut board, tap) = tapped_in_process(
        SimDevice::new(v1_spec(7)),
        quick(),
        on_identity(|p| p[1] = 3),
    );
    let err = board.identify().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Protocol, "{err}");
    assert!(
        err.to_string()
            .contains("speaks protocol version 3; this station speaks versions 1 and 2 only"),
        "{err}"
    );
    assert_eq!(tap.requests(), [Request::Identify]);
}

#[tokio::test]
async fn a_malformed_identity_is_reported_at_once_naming_the_field() {
    // Serial "ST-8" → "ST 8" (a space is outside the serial alphabet).
    let (mut board, tap) = tapped_in_process(
        SimDevice::new(v1_spec(8)),
        quick(),
        on_identity(|p| p[5] = b' '),
    );
    let err = board.identify().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Protocol, "{err}");
    let text = err.to_string();
    assert!(text.contains("malformed IDENTITY"), "{text}");
    assert!(text.contains("serial \"ST 8\""), "{text}");
    assert_eq!(tap.requests(), [Request::Identify], "not retried as lost");

    // A channel name that runs past the end of the payload.
    let (mut board, _) = tapped_in_process(
        SimDevice::new(v1_spec(9)),
        quick(),
        on_identity(|p| {
            p.pop();
        }),
    );
    let text = board.identify().await.unwrap_err().to_string();
    assert!(text.contains("channel name 7: runs past the end"), "{text}");
}

#[tokio::test]
async fn nack_codes_read_in_words() {
    let mut board = mock::in_process(SimDevice::new(spec(10)), quick());
    let err = board.start_stream().await.unwrap_err();
    assert!(
        err.to_string()
            .ends_with("refused START_STREAM: not configured (NACK code 6)"),
        "{err}"
    );
    // A code §5 does not list.
    let (mut board, _) = tapped_in_process(
        SimDevice::new(spec(11)),
        quick(),
        Box::new(|payload| {
            if payload.first() == Some(&msg::NACK) {
                payload[2] = 99;
            }
            true
        }),
    );
    let err = board.configure(0, 1).await.unwrap_err();
    assert!(
        err.to_string()
            .ends_with("refused CONFIGURE: unknown NACK code 99"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulated_block_outlives_a_vanished_host_on_the_serial_pty() {
    // 8 channels at 4 kHz in real time fill the pty's buffer in well under a second once
    // nobody reads; on main the bridge took the full line's write timeout for a dead port and
    // the block stopped answering.
    let server = PtyBoardServer::start(SimDevice::new(spec(12)), Pacing::RealTime).unwrap();
    {
        let mut first = open_serial(server.path(), &SerialSettings::default(), quick()).unwrap();
        first.identify().await.unwrap();
        first.configure(4000, 0xFF).await.unwrap();
        first.start_stream().await.unwrap();
        let mut samples = Vec::new();
        first.read_samples(&mut samples, 10).await.unwrap();
    } // the host vanishes mid-stream
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(std::path::Path::new(server.path()).exists());
    let mut second = open_serial(server.path(), &SerialSettings::default(), quick()).unwrap();
    let identity = second.identify().await.unwrap();
    second
        .reset_to_known_state(identity.all_channels_mask())
        .await
        .unwrap();
    configure_and_stream(&mut second).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulated_block_outlives_a_vanished_host_behind_slcan() {
    let server = SlcanBlockServer::start(SimDevice::new(spec(13)), 1).unwrap();
    let selector = format!("slcan:{}@1000000", server.path());
    {
        let bus = open_bus(&selector).await.unwrap();
        let mut first = strapcal_drivers::can::CanBoard::connect(bus, 1, CanSettings::default())
            .await
            .unwrap();
        first.identify().await.unwrap();
        first.configure(1000, 0xFF).await.unwrap();
        first.start_stream().await.unwrap();
        let mut samples = Vec::new();
        first.read_samples(&mut samples, 10).await.unwrap();
    } // the host vanishes mid-stream
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let bus = open_bus(&selector).await.unwrap();
    let mut second = strapcal_drivers::can::CanBoard::connect(bus, 1, CanSettings::default())
        .await
        .unwrap();
    let identity = second.identify().await.unwrap();
    second
        .reset_to_known_state(identity.all_channels_mask())
        .await
        .unwrap();
    configure_and_stream(&mut second).await;
}
