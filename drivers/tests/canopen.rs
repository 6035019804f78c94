//! The station's `Board` over CANopen: the simulated block as a CANopen node on the simulated
//! bus and behind the simulated slcan adapter on a pty, against `mock::in_process`; and every
//! bus fault giving its error.

use std::time::Duration;

use strapcal_drivers::can::canopen::sdo::SdoAbort;
use strapcal_drivers::can::slcan::{SlcanBitrate, open_slcan};
use strapcal_drivers::can::{CanBoard, CanBus, CanSettings, SimBus, SimFault};
use strapcal_drivers::mock::canopen_node::serve_canopen;
use strapcal_drivers::mock::{self, BlockSpec, SimDevice, SlcanPtyAdapter};
use strapcal_drivers::transport::LinkSettings;
use strapcal_drivers::{Board, ChannelCoefficients, ErrorKind, InputSource, SerialNumber};

const NODE: u8 = 5;

fn spec(seed: u64) -> BlockSpec {
    BlockSpec::random(seed, SerialNumber::parse(&format!("CAN-{seed}")).unwrap())
}

fn settings() -> CanSettings {
    CanSettings {
        sdo_timeout: Duration::from_millis(300),
        sample_timeout: Duration::from_millis(1000),
        heartbeat_consumer_time: Duration::from_millis(400),
        sdo_retries: 2,
    }
}

/// A simulated bus whose node tasks stop when it is dropped (a node streams until stopped).
struct TestBus {
    bus: SimBus,
    nodes: Vec<tokio::task::JoinHandle<strapcal_drivers::Result<()>>>,
}

impl std::ops::Deref for TestBus {
    type Target = SimBus;
    fn deref(&self) -> &SimBus {
        &self.bus
    }
}

impl Drop for TestBus {
    fn drop(&mut self) {
        self.nodes.iter().for_each(|n| n.abort());
    }
}

/// The node on a fresh simulated bus, and the station's board on the same bus.
async fn on_sim_bus(spec: BlockSpec) -> (CanBoard<impl CanBus>, TestBus) {
    let bus = SimBus::new();
    let station = bus.node("station");
    let node = tokio::spawn(serve_canopen(SimDevice::new(spec), NODE, bus.node("block")));
    let board = CanBoard::connect(station, NODE, settings()).await.unwrap();
    (
        board,
        TestBus {
            bus,
            nodes: vec![node],
        },
    )
}

/// Two stream segments of `n` samples each, all 8 channels, zero then sensor input.
async fn record(board: &mut dyn Board, n: usize) -> Vec<Vec<i32>> {
    board.configure(2000, 0xFF).await.unwrap();
    let mut codes = Vec::new();
    for input in [InputSource::Zero, InputSource::Sensor] {
        board.set_input(0xFF, input).await.unwrap();
        board.start_stream().await.unwrap();
        let mut samples = Vec::new();
        while samples.len() < n {
            let room = n - samples.len();
            board.read_samples(&mut samples, room).await.unwrap();
        }
        board.stop_stream().await.unwrap();
        for (i, s) in samples.iter().enumerate() {
            assert_eq!(s.sequence, i as u32, "{}", board.describe());
        }
        codes.extend(samples.into_iter().map(|s| s.codes));
    }
    codes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_seed_same_samples_over_the_simulated_bus_as_in_process() {
    for seed in [3, 11] {
        let mut serial = mock::in_process(SimDevice::new(spec(seed)), LinkSettings::default());
        let expected = record(&mut serial, 1500).await;
        let (mut can, _bus) = on_sim_bus(spec(seed)).await;
        assert_eq!(record(&mut can, 1500).await, expected, "seed {seed}");
        assert!(!can.link_stats().has_errors());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_samples_through_the_slcan_adapter_on_a_pty() {
    let seed = 7;
    let mut serial = mock::in_process(SimDevice::new(spec(seed)), LinkSettings::default());
    let expected = record(&mut serial, 500).await;
    let bus = SimBus::new();
    let adapter = SlcanPtyAdapter::start(bus.node("adapter")).unwrap();
    let node = tokio::spawn(serve_canopen(
        SimDevice::new(spec(seed)),
        NODE,
        bus.node("block"),
    ));
    let _bus = TestBus {
        bus,
        nodes: vec![node],
    };
    let slcan = open_slcan(adapter.path(), SlcanBitrate::MBIT_1)
        .await
        .unwrap();
    let mut can = CanBoard::connect(slcan, NODE, settings()).await.unwrap();
    assert!(
        can.describe().starts_with("slcan:/dev/"),
        "{}",
        can.describe()
    );
    assert_eq!(can.identify().await.unwrap().serial.as_str(), "CAN-7");
    assert_eq!(record(&mut can, 500).await, expected);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn identity_refusals_and_coefficients_over_canopen() {
    let spec = spec(21);
    let (mut board, _bus) = on_sim_bus(spec.clone()).await;
    let identity = board.identify().await.unwrap();
    assert_eq!(identity.serial, spec.serial);
    assert_eq!((identity.adc_bits, identity.channel_count), (24, 8));
    assert_eq!(
        identity.channel_names,
        ["ax", "ay", "az", "gx", "gy", "gz", "t1", "t2"]
    );

    let err = board.start_stream().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Nack, "{err}");
    assert!(
        err.to_string().contains("0x2102:00 (stream control)"),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains(&SdoAbort::DEVICE_STATE.to_string()),
        "{err}"
    );
    let err = board.configure(1_000_000, 0xFF).await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Nack, "{err}");
    assert!(err.to_string().contains("0x06090030"), "{err}");

    assert!(board.read_coefficients().await.unwrap().is_empty());
    let coefficients: Vec<_> = (0..8)
        .map(|i| ChannelCoefficients {
            offset_v: 1e-4 * f64::from(i) - 3.3e-4,
            gain: 1.0 + 1e-5 * f64::from(i),
        })
        .collect();
    board.write_coefficients(&coefficients).await.unwrap();
    assert_eq!(
        board.read_coefficients().await.unwrap(),
        coefficients,
        "bit for bit"
    );
    let err = board
        .write_coefficients(&coefficients[..3])
        .await
        .unwrap_err();
    assert_eq!(
        err.kind(),
        ErrorKind::Nack,
        "a partial table is refused: {err}"
    );
    assert_eq!(
        board.read_coefficients().await.unwrap(),
        coefficients,
        "nothing half-stored"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_reset_over_nmt_keeps_its_nvm_and_streams_again() {
    use strapcal_drivers::can::canopen::nmt::NmtCommand;
    let (mut board, _bus) = on_sim_bus(spec(5)).await;
    let coefficients = vec![
        ChannelCoefficients {
            offset_v: 1e-3,
            gain: 0.999
        };
        8
    ];
    board.write_coefficients(&coefficients).await.unwrap();
    let before = record(&mut board, 200).await;
    board.nmt(NmtCommand::ResetNode).await.unwrap();
    assert_eq!(board.read_coefficients().await.unwrap(), coefficients);
    let after = record(&mut board, 200).await;
    assert_eq!(after.len(), before.len());
    board.nmt(NmtCommand::EnterPreOperational).await.unwrap();
    board.configure(2000, 0b11).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    board.read_samples(&mut samples, 10).await.unwrap();
    assert_eq!(
        samples[0].codes.len(),
        2,
        "started again from pre-operational"
    );
}

/// Streams until an error; the error.
async fn stream_until_error(board: &mut dyn Board) -> strapcal_drivers::Error {
    board.configure(2000, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    loop {
        if let Err(e) = board.read_samples(&mut samples, 256).await {
            return e;
        }
        assert!(
            samples.len() < 1_000_000,
            "no fault within a million samples"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bus_faults_each_give_their_error() {
    // A TPDO lost on the bus: a counter gap or an incomplete set, named as lost frames.
    let (mut board, bus) = on_sim_bus(spec(1)).await;
    bus.inject(SimFault::Drop {
        id: 0x285,
        nth: 100,
    });
    let err = stream_until_error(&mut board).await;
    assert_eq!(err.kind(), ErrorKind::Protocol, "{err}");
    assert!(err.to_string().contains("lost frames"), "{err}");
    assert!(board.link_stats().lost_samples > 0);

    // An error frame.
    let (mut board, bus) = on_sim_bus(spec(1)).await;
    bus.inject(SimFault::ErrorFrame {
        after_frames: bus.frames_sent() + 500,
    });
    let err = stream_until_error(&mut board).await;
    assert_eq!(err.kind(), ErrorKind::Protocol, "{err}");
    assert!(err.to_string().contains("error frame"), "{err}");

    // Bus-off.
    let (mut board, bus) = on_sim_bus(spec(1)).await;
    bus.inject(SimFault::BusOff {
        after_frames: bus.frames_sent() + 500,
    });
    let err = stream_until_error(&mut board).await;
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
    assert!(err.to_string().contains("bus-off"), "{err}");

    // Lost SDO responses: the transfer is started again; a lost answer to stream start is
    // recovered with stop, then start (responses 0 and 1 answer CONFIGURE, 2 is the start).
    let (mut board, bus) = on_sim_bus(spec(1)).await;
    bus.inject(SimFault::Drop { id: 0x585, nth: 2 });
    board.configure(2000, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    board.read_samples(&mut samples, 10).await.unwrap();
    assert_eq!(samples[0].sequence, 0);
    board.stop_stream().await.unwrap();
    // Responses 3 and 4 answered the recovery, 5 the stop: 6 is the first of IDENTIFY.
    bus.inject(SimFault::Drop { id: 0x585, nth: 6 });
    assert_eq!(board.identify().await.unwrap().serial.as_str(), "CAN-1");
    assert_eq!(
        bus.frames_dropped(),
        2,
        "both responses were lost and recovered"
    );

    // A node that goes silent: its heartbeat stops too.
    let mut silent = spec(1);
    silent.faults.silent_after_samples = Some(300);
    let (mut board, _bus) = on_sim_bus(silent).await;
    let err = stream_until_error(&mut board).await;
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
    assert!(err.to_string().contains("no heartbeat"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_node_at_the_id_is_an_sdo_timeout() {
    let (board, bus) = on_sim_bus(spec(2)).await;
    drop(board);
    let mut other = CanBoard::connect(
        bus.node("station"),
        NODE + 1,
        CanSettings {
            heartbeat_consumer_time: Duration::from_secs(30),
            ..settings()
        },
    )
    .await
    .unwrap();
    let err = other.identify().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(err.to_string().contains("0x05040000"), "{err}");
}

/// End-to-end throughput, simulated node → simulated bus → `CanBoard`, printed, not asserted
/// (`cargo test --release -p strapcal-drivers --test canopen -- --ignored --nocapture`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "benchmark: prints sample sets/s"]
async fn end_to_end_throughput() {
    let (mut board, _bus) = on_sim_bus(spec(4)).await;
    board.configure(4000, 0xFF).await.unwrap();
    board.start_stream().await.unwrap();
    let start = std::time::Instant::now();
    let mut samples = Vec::with_capacity(1 << 16);
    let mut total = 0usize;
    while total < 200_000 {
        samples.clear();
        board.read_samples(&mut samples, 4096).await.unwrap();
        total += samples.len();
    }
    let s = start.elapsed().as_secs_f64();
    board.stop_stream().await.unwrap();
    println!(
        "node → SimBus → CanBoard: {total} sample sets (4 TPDOs each) in {s:.3} s = {:.0} sets/s, {:.0} frames/s",
        total as f64 / s,
        4.0 * total as f64 / s
    );
}

/// The same samples over a Linux vcan interface (node and station on two SocketCAN sockets).
/// Needs `vcan0` up: `ip link add vcan0 type vcan && ip link set vcan0 up`.
#[cfg(target_os = "linux")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a vcan0 interface (this machine's kernel has no CAN)"]
async fn same_samples_over_socketcan_vcan0() {
    use strapcal_drivers::can::socketcan::SocketCanBus;
    let seed = 9;
    let mut serial = mock::in_process(SimDevice::new(spec(seed)), LinkSettings::default());
    let expected = record(&mut serial, 500).await;
    let node_bus = SocketCanBus::open("vcan0").unwrap();
    let node = tokio::spawn(serve_canopen(SimDevice::new(spec(seed)), NODE, node_bus));
    let mut can = CanBoard::connect(SocketCanBus::open("vcan0").unwrap(), NODE, settings())
        .await
        .unwrap();
    assert_eq!(can.describe(), "socketcan:vcan0 node 5");
    assert_eq!(record(&mut can, 500).await, expected);
    node.abort();
}

/// What the station's selector path does: `open_bus("slcan:…")` to the served block, and the
/// in-process CAN block, both giving the in-process serial samples.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn selector_and_ready_made_servers_give_the_same_samples() {
    use strapcal_drivers::can::open_bus;
    use strapcal_drivers::mock::{SlcanBlockServer, can_in_process};
    let seed = 13;
    let mut serial = mock::in_process(SimDevice::new(spec(seed)), LinkSettings::default());
    let expected = record(&mut serial, 300).await;

    let server = SlcanBlockServer::start(SimDevice::new(spec(seed)), NODE).unwrap();
    let bus = open_bus(&format!("slcan:{}@500000", server.path()))
        .await
        .unwrap();
    let mut over_pty = CanBoard::connect(bus, NODE, settings()).await.unwrap();
    assert_eq!(record(&mut over_pty, 300).await, expected);

    let mut direct = can_in_process(SimDevice::new(spec(seed)), NODE, settings())
        .await
        .unwrap();
    assert_eq!(record(&mut direct, 300).await, expected);
}

/// Random frames on the node's COB-IDs (SDO response, TPDOs, heartbeat) while the station
/// works: every call ends in a result or an error, never a panic or a hang. Seeded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn random_frames_on_the_bus_never_panic_the_station() {
    use strapcal_drivers::can::CanFrame;
    let mut state = 0xDEAD_BEEF_1234_5678u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let quick = CanSettings {
        sdo_timeout: Duration::from_millis(50),
        sample_timeout: Duration::from_millis(100),
        heartbeat_consumer_time: Duration::from_millis(400),
        sdo_retries: 0,
    };
    for round in 0..12 {
        let bus = SimBus::new();
        let station = bus.node("station");
        let node = tokio::spawn(serve_canopen(
            SimDevice::new(spec(round)),
            NODE,
            bus.node("block"),
        ));
        let bus = TestBus {
            bus,
            nodes: vec![node],
        };
        let mut board = CanBoard::connect(station, NODE, quick).await.unwrap();
        let mut noise = bus.node("noise");
        let ids = [0x585u16, 0x185, 0x285, 0x385, 0x485, 0x705, 0x000, 0x080];
        for _ in 0..50 {
            let id = ids[(next() % ids.len() as u64) as usize];
            let data: Vec<u8> = (0..next() % 9).map(|_| next() as u8).collect();
            noise
                .send(&CanFrame::standard(id, &data).unwrap())
                .await
                .unwrap();
        }
        let _ = board.identify().await;
        let _ = board.configure(2000, (next() as u32) & 0xFF | 1).await;
        let _ = board.start_stream().await;
        let mut samples = Vec::new();
        for _ in 0..20 {
            if board.read_samples(&mut samples, 64).await.is_err() {
                break;
            }
            let id = ids[(next() % ids.len() as u64) as usize];
            let data: Vec<u8> = (0..next() % 9).map(|_| next() as u8).collect();
            noise
                .send(&CanFrame::standard(id, &data).unwrap())
                .await
                .unwrap();
        }
        let _ = board.stop_stream().await;
    }
}

/// Protocol v2's model image over CANopen (0x2400, `docs/protocol.md` §9.6): the host's
/// chunked write goes to the node as one segmented domain, is read back, activated, and the
/// active image reads back whole; a second write goes to the other slot.
#[tokio::test]
async fn the_model_image_goes_through_sdo_domains() {
    use strapcal_drivers::nvm::transfer::{read_active_image, write_image};
    let spec = spec(40);
    let (mut board, _bus) = on_sim_bus(spec.clone()).await;
    let identity = board.identify().await.unwrap();
    assert_eq!(identity.protocol_version, 2);
    assert!(identity.has_capability(strapcal_drivers::board::capability::MODEL_IMAGE));
    assert_eq!(read_active_image(&mut board).await.unwrap(), None);
    // An image large enough for many segments: the channels and two sections of padding
    // under an extension id (skipped by readers).
    let model = strapcal_drivers::nvm::BlockModel {
        channels: spec.true_channel_coefficients(),
        axes: strapcal_drivers::nvm::AxisMap {
            channel: [0, 1, 2, 3, 4, 5],
            units_per_v: [29.4, 29.4, 29.4, 0.035, 0.035, 0.035],
        },
        accelerometers: None,
        gyros: None,
        thermal: Vec::new(),
        temperature_sensors: Vec::new(),
        metadata: strapcal_drivers::nvm::Metadata {
            serial: spec.serial.to_string(),
            station_id: "can".into(),
            software_version: "test".into(),
            calibrated_at: "2026-12-17T00:00:00Z".into(),
            run_id: 1,
            sets: Vec::new(),
        },
    };
    let image = model.encode().unwrap();
    let started = std::time::Instant::now();
    let report = write_image(&mut board, &image).await.unwrap();
    let elapsed = started.elapsed();
    assert_eq!(report.slot, 0);
    assert_eq!(read_active_image(&mut board).await.unwrap().unwrap(), image);
    let mut second = model.clone();
    second.metadata.run_id = 2;
    let second = second.encode().unwrap();
    let report = write_image(&mut board, &second).await.unwrap();
    assert_eq!((report.slot, report.generation), (1, 2));
    assert_eq!(
        read_active_image(&mut board).await.unwrap().unwrap(),
        second
    );
    println!(
        "{} bytes written over the simulated bus in {elapsed:?}",
        image.len()
    );
    // A v1 node has no 0x2400: the host sees no capability, and a write is refused.
    let mut v1 = spec.clone();
    v1.protocol_version = 1;
    let (mut board, _bus) = on_sim_bus(v1).await;
    let identity = board.identify().await.unwrap();
    assert!(identity.capabilities.is_empty());
    let e = write_image(&mut board, &image).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Nack, "{e}");
}
