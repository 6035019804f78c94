//! Model write benchmark: how long a protocol v2 model write (chunks, read-back,
//! activation) and a read-back of the active model take, computed from the bytes on the
//! wire at 921 600 baud and measured over the simulated links (in-process pipe, and the real
//! `serialport` path over a pty, which runs at memory speed: a pty does not pace bytes at the
//! baud rate, so the measured figure is the host's and firmware's own cost).
//!
//! Over CANopen the image moves as one segmented domain (0x2400:1, `docs/protocol.md` §9.6):
//! the bus time is computed from the frames at 1 Mbit/s, and the host and node cost measured
//! over the simulated bus (which does not pace frames).
//!
//! Two images: a calibrated block without thermal model (8 channels, accelerometers, gyros)
//! and one with the three thermal groups at order 3. Run with `cargo bench --bench
//! model_write`; median of 7 of each.

use std::time::{Duration, Instant};

use strapcal_drivers::can::{CanBoard, CanSettings, SimBus};
use strapcal_drivers::mock::canopen_node::serve_canopen;
use strapcal_drivers::mock::{BlockSpec, Pacing, PtyBoardServer, SimDevice, in_process};
use strapcal_drivers::nvm::transfer::{read_active_image, write_image};
use strapcal_drivers::nvm::{
    AccelSection, AxisMap, BlockModel, GyroSection, Metadata, SetKind, SetReference,
    TemperatureRole, TemperatureTransfer, ThermalGroup, ThermalPolynomial, ThermalTarget,
};
use strapcal_drivers::protocol::{MAX_MODEL_CHUNK, Request, Response};
use strapcal_drivers::transport::{LinkSettings, SerialSettings, open_serial};
use strapcal_drivers::{Board, SerialNumber};

const BAUD: f64 = 921_600.0;

fn model(thermal: bool) -> BlockModel {
    let eye = [
        [1.0, 1e-4, -2e-4],
        [3e-5, 1.0001, 1e-4],
        [-1e-4, 2e-5, 0.9999],
    ];
    let poly = |target: u16, c0: f64| ThermalPolynomial {
        target,
        coefficients: vec![c0, 1e-6, 1e-8, 1e-10],
    };
    BlockModel {
        channels: (0..8)
            .map(|i| strapcal_drivers::ChannelCoefficients {
                offset_v: 1e-4 * f64::from(i),
                gain: 1.0 + 1e-5 * f64::from(i),
            })
            .collect(),
        axes: AxisMap {
            channel: [0, 1, 2, 3, 4, 5],
            units_per_v: [29.4, 29.4, 29.4, 0.0349, 0.0349, 0.0349],
        },
        accelerometers: Some(AccelSection {
            bias_mps2: [0.01, -0.02, 0.03],
            scale_misalignment: eye,
            pendulosity: None,
        }),
        gyros: Some(GyroSection {
            bias_rad_s: [1e-5, -2e-5, 3e-5],
            scale_misalignment: eye,
            g_sensitivity_rad_s_per_mps2: [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]],
        }),
        thermal: if thermal {
            vec![
                ThermalGroup {
                    target: ThermalTarget::Accelerometers,
                    index: TemperatureRole::Accelerometers,
                    t0_c: 25.0,
                    range_c: [-40.0, 60.0],
                    margin_c: 1.0,
                    polynomials: (0..12).map(|t| poly(t, 0.0)).collect(),
                },
                ThermalGroup {
                    target: ThermalTarget::Gyros,
                    index: TemperatureRole::Gyros,
                    t0_c: 25.0,
                    range_c: [-40.0, 60.0],
                    margin_c: 1.0,
                    polynomials: (0..21).map(|t| poly(t, 0.0)).collect(),
                },
                ThermalGroup {
                    target: ThermalTarget::Channels,
                    index: TemperatureRole::Accelerometers,
                    t0_c: 25.0,
                    range_c: [-40.0, 60.0],
                    margin_c: 1.0,
                    polynomials: (0..16).map(|t| poly(t, f64::from(t % 2))).collect(),
                },
            ]
        } else {
            Vec::new()
        },
        temperature_sensors: [
            (TemperatureRole::Accelerometers, 6),
            (TemperatureRole::Gyros, 7),
        ]
        .map(|(role, channel)| TemperatureTransfer {
            role,
            channel,
            calibrated: true,
            v0_v: 0.25,
            coefficients: vec![25.0, 100.0, 0.1],
            range_v: [-0.15, 0.6],
        })
        .to_vec(),
        metadata: Metadata {
            serial: "SB-BENCH".into(),
            station_id: "strapcal-station".into(),
            software_version: "strapcal bench".into(),
            calibrated_at: "2026-12-17T07:00:00Z".into(),
            run_id: 17,
            sets: [
                SetKind::Channels,
                SetKind::Accelerometers,
                SetKind::Gyros,
                SetKind::Thermal,
            ]
            .map(|kind| SetReference {
                kind,
                set_id: 1,
                run_id: 17,
                sha256: [0x5A; 32],
            })
            .to_vec(),
        },
    }
}

/// Wire bytes (host → board, board → host) of a write (status, chunks, read-back,
/// activation, status) and of a read-back (status, header, image) of `image`.
fn wire_bytes(image: &[u8]) -> ((usize, usize), (usize, usize)) {
    let frame = |r: Request| r.to_frame().len();
    let answer = |r: Response| r.to_frame().len();
    let ack = |t: u8| answer(Response::Ack { request: t });
    let status = strapcal_drivers::ModelStatus {
        active: Some(0),
        slot_capacity: 16384,
        max_chunk: MAX_MODEL_CHUNK as u16,
        slots: Default::default(),
    };
    let status_bytes = (
        frame(Request::ModelStatus),
        answer(Response::ModelSlots(status)),
    );
    let mut write = (2 * status_bytes.0, 2 * status_bytes.1);
    let mut read_back = (0, 0);
    for (k, chunk) in image.chunks(MAX_MODEL_CHUNK).enumerate() {
        let offset = (k * MAX_MODEL_CHUNK) as u32;
        write.0 += frame(Request::WriteModel {
            slot: 1,
            offset,
            data: chunk.to_vec(),
        });
        write.1 += ack(0x09);
        read_back.0 += frame(Request::ReadModel {
            slot: 1,
            offset,
            len: chunk.len() as u16,
        });
        read_back.1 += answer(Response::ModelData {
            slot: 1,
            offset,
            data: chunk.to_vec(),
        });
    }
    write.0 += read_back.0
        + frame(Request::ActivateModel {
            slot: 1,
            image_len: image.len() as u32,
            image_crc: 0,
        });
    write.1 += read_back.1 + ack(0x0B);
    // Reading the active model: status, the 16-byte header, then the image.
    let header = (
        frame(Request::ReadModel {
            slot: 1,
            offset: 0,
            len: 16,
        }),
        answer(Response::ModelData {
            slot: 1,
            offset: 0,
            data: vec![0; 16],
        }),
    );
    let read = (
        status_bytes.0 + header.0 + read_back.0,
        status_bytes.1 + header.1 + read_back.1,
    );
    (write, read)
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

async fn measure(board: &mut dyn Board, image: &[u8]) -> (Duration, Duration) {
    board.identify().await.unwrap();
    let (mut w, mut r) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        let t = Instant::now();
        write_image(board, image).await.unwrap();
        w.push(t.elapsed());
        let t = Instant::now();
        let back = read_active_image(board).await.unwrap().unwrap();
        r.push(t.elapsed());
        assert_eq!(back, image);
    }
    (median(w), median(r))
}

#[tokio::main]
async fn main() {
    println!(
        "machine: {} logical CPUs; model write and read-back, median of 7",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    for thermal in [false, true] {
        let image = model(thermal).encode().unwrap();
        let ((wh, wb), (rh, rb)) = wire_bytes(&image);
        let at_baud = |bytes: usize| bytes as f64 * 10.0 / BAUD * 1e3;
        println!(
            "\nimage {} ({} bytes, {} chunks of ≤ {MAX_MODEL_CHUNK})",
            if thermal {
                "with thermal model"
            } else {
                "without thermal model"
            },
            image.len(),
            image.len().div_ceil(MAX_MODEL_CHUNK)
        );
        println!(
            "  computed at 921600 baud 8N1: write {wh} + {wb} bytes = {:.1} ms (half duplex, \
             no NVM programming time); read-back {rh} + {rb} bytes = {:.1} ms",
            at_baud(wh + wb),
            at_baud(rh + rb)
        );
        let spec = BlockSpec::random(7, SerialNumber::parse("SB-BENCH").unwrap());
        let mut pipe = in_process(SimDevice::new(spec.clone()), LinkSettings::default());
        let (w, r) = measure(&mut pipe, &image).await;
        println!(
            "  measured, in-process pipe: write {:.2} ms, read-back {:.2} ms",
            w.as_secs_f64() * 1e3,
            r.as_secs_f64() * 1e3
        );
        let server = PtyBoardServer::start(SimDevice::new(spec), Pacing::Simulated).unwrap();
        let mut pty = open_serial(
            server.path(),
            &SerialSettings::default(),
            LinkSettings::default(),
        )
        .unwrap();
        let (w, r) = measure(&mut pty, &image).await;
        println!(
            "  measured, serialport over a pty (memory speed): write {:.2} ms, read-back {:.2} ms",
            w.as_secs_f64() * 1e3,
            r.as_secs_f64() * 1e3
        );
        // CANopen SDO segmented transfer of 0x2400:1 at 1 Mbit/s. Initiate + response, then
        // per 7 data bytes a segment and its response, each a standard frame with DLC 8:
        // 47 + 64 bits + at most 24 stuff bits.
        let segments = image.len().div_ceil(7);
        let frames = 2 + 2 * segments;
        let (best, worst) = (frames * 111, frames * 135);
        println!(
            "  computed, CANopen SDO segmented at 1 Mbit/s: {frames} frames on the bus \
             (initiate, {segments} segments, each with its response), {:.1}–{:.1} ms for a \
             write or a read-back",
            best as f64 / 1e3,
            worst as f64 / 1e3
        );
        let bus = SimBus::new();
        let station = bus.node("station");
        let spec = BlockSpec::random(7, SerialNumber::parse("SB-BENCH").unwrap());
        let node = tokio::spawn(serve_canopen(SimDevice::new(spec), 1, bus.node("block")));
        let mut can = CanBoard::connect(station, 1, CanSettings::default())
            .await
            .unwrap();
        let (w, r) = measure(&mut can, &image).await;
        println!(
            "  measured, CanBoard over the simulated bus (no bit timing): write {:.2} ms, \
             read-back {:.2} ms",
            w.as_secs_f64() * 1e3,
            r.as_secs_f64() * 1e3
        );
        node.abort();
    }
}
