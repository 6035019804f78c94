//! Protocol v2's model requests (`docs/protocol.md` §10) against the simulated firmware: a
//! write and read-back over the byte stream, a power cut at every chunk of a write, v1 boards,
//! and the compensated stream.

use strapcal_drivers::mock::{BlockSpec, SimBoard, SimDevice, in_process};
use strapcal_drivers::nvm::transfer::{read_active_image, write_image};
use strapcal_drivers::nvm::{BlockModel, Metadata, decode};
use strapcal_drivers::protocol::{Request, Response};
use strapcal_drivers::transport::LinkSettings;
use strapcal_drivers::{Board, ErrorKind, OutputMode, SerialNumber};

fn spec(seed: u64) -> BlockSpec {
    BlockSpec::random(seed, SerialNumber::parse(&format!("NV-{seed:03}")).unwrap())
}

/// The model a station that calibrated the simulated block perfectly would write.
fn truth_model(spec: &BlockSpec, run_id: i64) -> BlockModel {
    let metadata = Metadata {
        serial: spec.serial.to_string(),
        station_id: "test".into(),
        software_version: "test".into(),
        calibrated_at: "2026-12-17T00:00:00Z".into(),
        run_id,
        sets: Vec::new(),
    };
    spec.truth_model(9.81, metadata).expect("a standard block")
}

#[tokio::test]
async fn a_model_written_over_the_byte_stream_reads_back_and_alternates_slots() {
    let spec = spec(1);
    let mut board = in_process(SimDevice::new(spec.clone()), LinkSettings::default());
    let identity = board.identify().await.unwrap();
    assert_eq!(identity.protocol_version, 2);
    assert!(identity.has_capability(1) && identity.has_capability(2));
    assert_eq!(read_active_image(&mut board).await.unwrap(), None);
    let mut slots = Vec::new();
    for run in 1..=3 {
        let image = truth_model(&spec, run).encode().unwrap();
        let report = write_image(&mut board, &image).await.unwrap();
        assert_eq!(report.chunks, image.len().div_ceil(512));
        assert_eq!(report.generation, run as u32);
        slots.push(report.slot);
        let read = read_active_image(&mut board).await.unwrap().unwrap();
        assert_eq!(read, image);
        assert_eq!(decode(&read).unwrap().metadata.run_id, run);
    }
    assert_eq!(slots, [0, 1, 0]);
}

/// `docs/nvm.md` §6 over the protocol: the power goes during chunk k of a write (for every k,
/// at its first, middle and last byte) or during the activation's commit record; powered up
/// again, the block runs the old model, and never anything else.
#[test]
fn a_power_cut_at_every_chunk_boots_the_old_or_the_new_model() {
    let spec = spec(2);
    let old = truth_model(&spec, 1);
    let new = {
        let mut m = truth_model(&spec, 2);
        m.gyros.as_mut().unwrap().bias_rad_s[0] += 1e-5;
        m
    };
    let old_image = old.encode().unwrap();
    let new_image = new.encode().unwrap();
    let crc = |image: &[u8]| u32::from_le_bytes(image[12..16].try_into().unwrap());
    // Bytes programmed by writing an image into an empty slot and activating it.
    let write_bytes = |image: &[u8]| 20 + image.len() as u64 + 20;
    let before = write_bytes(&old_image);
    let mut cuts: Vec<u64> = Vec::new();
    let chunks = new_image.len().div_ceil(512) as u64;
    for k in 0..chunks {
        let start = 20 + k * 512;
        let len = (new_image.len() as u64 - k * 512).min(512);
        cuts.extend([start, start + len / 2, start + len - 1]);
    }
    let image_end = 20 + new_image.len() as u64;
    cuts.extend((0..20).map(|b| image_end + b));
    let mut booted_old = 0;
    for &cut in &cuts {
        let mut spec = spec.clone();
        spec.faults.power_cut_after_nvm_bytes = Some(before + cut);
        let mut device = SimDevice::new(spec);
        let send = |device: &mut SimDevice, request: Request| match device.handle(request) {
            strapcal_drivers::mock::device::Reply::Send(r) => Some(r),
            strapcal_drivers::mock::device::Reply::Nothing => None,
        };
        let write = |device: &mut SimDevice, slot: u8, image: &[u8]| -> bool {
            for (k, chunk) in image.chunks(512).enumerate() {
                let answer = send(
                    device,
                    Request::WriteModel {
                        slot,
                        offset: (k * 512) as u32,
                        data: chunk.to_vec(),
                    },
                );
                if !matches!(answer, Some(Response::Ack { .. })) {
                    return false;
                }
            }
            let answer = send(
                device,
                Request::ActivateModel {
                    slot,
                    image_len: image.len() as u32,
                    image_crc: crc(image),
                },
            );
            matches!(answer, Some(Response::Ack { .. }))
        };
        assert!(write(&mut device, 0, &old_image), "the first write");
        assert!(
            !write(&mut device, 1, &new_image),
            "cut {cut}: the write went through"
        );
        assert!(device.is_silent(), "cut {cut}: the board should be dead");
        device.power_cycle();
        let loaded = device
            .loaded_model()
            .expect("a model after the cut")
            .model();
        assert_eq!(loaded, &old, "cut after {cut} bytes of the new write");
        assert_eq!(device.model_status().active, Some(0));
        booted_old += 1;
        // The block works again: the same write now goes through.
        assert!(
            write(&mut device, 1, &new_image),
            "cut {cut}: rewrite after power-up"
        );
        device.power_cycle();
        assert_eq!(device.loaded_model().unwrap().model(), &new);
    }
    assert_eq!(booted_old, cuts.len());
    assert!(cuts.len() >= 3 * chunks as usize + 20);
}

#[tokio::test]
async fn a_v1_board_is_spoken_to_in_v1_and_a_v3_board_is_refused() {
    let mut spec1 = spec(3);
    spec1.protocol_version = 1;
    let mut board = in_process(SimDevice::new(spec1.clone()), LinkSettings::default());
    let identity = board.identify().await.unwrap();
    assert_eq!(identity.protocol_version, 1);
    assert!(identity.capabilities.is_empty());
    let image = truth_model(&spec1, 1).encode().unwrap();
    let e = write_image(&mut board, &image).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Protocol);
    assert!(e.message().contains("speaks protocol version 1"), "{e}");
    // The v1 requests still work on it.
    board
        .write_coefficients(&spec1.true_channel_coefficients())
        .await
        .unwrap();
    // Over the direct board, a v1 firmware answers a v2 request with NACK 1.
    let mut direct = SimBoard::new(SimDevice::new(spec1));
    let e = direct.model_status().await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Nack, "{e}");
    assert!(e.to_string().contains("unknown message"), "{e}");
}

#[tokio::test]
async fn compensated_output_reads_gravity_and_earth_rate_at_rest() {
    let spec = spec(4);
    let mut board = in_process(SimDevice::new(spec.clone()), LinkSettings::default());
    let identity = board.identify().await.unwrap();
    let e = board.set_output(OutputMode::Compensated).await.unwrap_err();
    assert!(e.to_string().contains("no model"), "{e}");
    let image = truth_model(&spec, 1).encode().unwrap();
    write_image(&mut board, &image).await.unwrap();
    board.set_output(OutputMode::Compensated).await.unwrap();
    board
        .configure(1000, identity.all_channels_mask())
        .await
        .unwrap();
    board.start_stream().await.unwrap();
    let mut frames = Vec::new();
    while frames.len() < 2000 {
        board.read_compensated(&mut frames, 2000).await.unwrap();
    }
    board.stop_stream().await.unwrap();
    let mean = |f: &dyn Fn(&strapcal_drivers::CompensatedSample) -> f32| {
        frames.iter().map(|s| f64::from(f(s))).sum::<f64>() / frames.len() as f64
    };
    // Level, Z up, X north at 55° N: f = (0, 0, +9.81) m/s², ω = Ω·(cos φ, 0, sin φ).
    let omega = 7.292115e-5;
    let lat = 55f64.to_radians();
    let az = mean(&|s| s.accel_mps2[2]);
    assert!((az - 9.81).abs() < 1e-3, "a_z {az}");
    assert!(mean(&|s| s.accel_mps2[0]).abs() < 1e-3);
    // The truth model leaves the DNG-15's noise and bias instability: 2000 samples of 1 ms
    // average the rate to well under 0.5 °/h = 2.4e-6 rad/s.
    let wz = mean(&|s| s.rate_rad_s[2]);
    assert!((wz - omega * lat.sin()).abs() < 5e-6, "ω_z {wz}");
    let wx = mean(&|s| s.rate_rad_s[0]);
    assert!((wx - omega * lat.cos()).abs() < 5e-6, "ω_x {wx}");
    assert!(
        frames
            .windows(2)
            .all(|w| w[1].sequence == w[0].sequence + 1)
    );
}

/// A model whose S is singular is refused at activation (NACK 7) and never committed: the
/// block keeps running its previous model.
#[tokio::test]
async fn a_singular_model_is_not_activated() {
    let spec = spec(5);
    let mut board = SimBoard::new(SimDevice::new(spec.clone()));
    let good = truth_model(&spec, 1).encode().unwrap();
    write_image(&mut board, &good).await.unwrap();
    let mut bad = truth_model(&spec, 2);
    bad.accelerometers.as_mut().unwrap().scale_misalignment[2] = [0.0; 3];
    let e = write_image(&mut board, &bad.encode().unwrap())
        .await
        .unwrap_err();
    assert!(e.to_string().contains("bad image"), "{e}");
    assert_eq!(read_active_image(&mut board).await.unwrap().unwrap(), good);
    board.device_mut().power_cycle();
    assert_eq!(
        board
            .device()
            .loaded_model()
            .unwrap()
            .model()
            .metadata
            .run_id,
        1
    );
}

/// The simulated block `spec` as CANopen node 5 on a simulated bus, and the host's board on
/// it (abort the node's task when done: it streams until stopped).
async fn can_node(
    spec: BlockSpec,
) -> (
    strapcal_drivers::can::CanBoard<strapcal_drivers::can::SimBusNode>,
    tokio::task::JoinHandle<strapcal_drivers::Result<()>>,
) {
    use strapcal_drivers::can::{CanBoard, CanSettings, SimBus};
    let bus = SimBus::new();
    let node = tokio::spawn(strapcal_drivers::mock::canopen_node::serve_canopen(
        SimDevice::new(spec),
        5,
        bus.node("block"),
    ));
    let board = CanBoard::connect(bus.node("station"), 5, CanSettings::default())
        .await
        .unwrap();
    (board, node)
}

/// `n` compensated samples from `board`: identify, a refusal without a model, the model
/// written, compensated output (a switch while streaming refused), then raw codes again.
async fn compensated_run(
    board: &mut dyn Board,
    image: &[u8],
    n: usize,
) -> Vec<strapcal_drivers::CompensatedSample> {
    use strapcal_drivers::board::capability::COMPENSATED_OUTPUT;
    let identity = board.identify().await.unwrap();
    assert!(identity.has_capability(COMPENSATED_OUTPUT), "{identity:?}");
    let e = board.set_output(OutputMode::Compensated).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Nack, "{}: {e}", board.describe());
    write_image(board, image).await.unwrap();
    board.set_output(OutputMode::Compensated).await.unwrap();
    board
        .configure(1000, identity.all_channels_mask())
        .await
        .unwrap();
    board.start_stream().await.unwrap();
    let e = board.set_output(OutputMode::Raw).await.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Nack, "{}: {e}", board.describe());
    let mut frames = Vec::new();
    while frames.len() < n {
        let room = n - frames.len();
        board.read_compensated(&mut frames, room).await.unwrap();
    }
    board.stop_stream().await.unwrap();
    board.set_output(OutputMode::Raw).await.unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    board.read_samples(&mut samples, 10).await.unwrap();
    board.stop_stream().await.unwrap();
    assert_eq!(samples[0].codes.len(), identity.channel_count as usize);
    frames
}

/// Compensated TPDOs (`docs/protocol.md` §9.7): the same block over CANopen sends the serial
/// COMPENSATED frames' values, the REAL32s bit for bit and the temperatures to 0.01 °C, in
/// order; the node refuses compensated output without a model and a switch while streaming.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn compensated_tpdos_carry_the_serial_frames_values() {
    for seed in [4, 9] {
        let spec = spec(seed);
        let image = truth_model(&spec, 1).encode().unwrap();
        let mut serial = in_process(SimDevice::new(spec.clone()), LinkSettings::default());
        let expected = compensated_run(&mut serial, &image, 1500).await;
        let (mut can, node) = can_node(spec).await;
        let got = compensated_run(&mut can, &image, 1500).await;
        node.abort();
        assert!(!can.link_stats().has_errors(), "{:?}", can.link_stats());
        assert_eq!(got.len(), expected.len());
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(g.sequence, i as u32, "seed {seed}");
            assert_eq!(g.status, e.status, "seed {seed} sample {i}");
            assert_eq!(
                (
                    g.accel_mps2.map(f32::to_bits),
                    g.rate_rad_s.map(f32::to_bits)
                ),
                (
                    e.accel_mps2.map(f32::to_bits),
                    e.rate_rad_s.map(f32::to_bits)
                ),
                "seed {seed} sample {i}"
            );
            for (a, b) in g.temperature_c.iter().zip(e.temperature_c) {
                assert!(
                    (a.is_nan() && b.is_nan()) || (a - b).abs() <= 0.0051,
                    "seed {seed} sample {i}: {a} vs {b}"
                );
            }
        }
    }
}

/// A node reset (NMT) puts the node back in raw output; the host follows the node's mode at
/// the next stream start instead of assembling raw TPDOs as compensated ones.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_node_reset_the_host_streams_what_the_node_sends() {
    use strapcal_drivers::can::canopen::nmt::NmtCommand;
    let spec = spec(12);
    let (mut can, node) = can_node(spec.clone()).await;
    let identity = can.identify().await.unwrap();
    write_image(&mut can, &truth_model(&spec, 1).encode().unwrap())
        .await
        .unwrap();
    can.set_output(OutputMode::Compensated).await.unwrap();
    can.nmt(NmtCommand::ResetNode).await.unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    can.configure(1000, identity.all_channels_mask())
        .await
        .unwrap();
    can.start_stream().await.unwrap();
    let mut samples = Vec::new();
    can.read_samples(&mut samples, 10).await.unwrap();
    can.stop_stream().await.unwrap();
    node.abort();
    assert_eq!(samples[0].codes.len(), usize::from(identity.channel_count));
    assert!(!can.link_stats().has_errors(), "{:?}", can.link_stats());
}
