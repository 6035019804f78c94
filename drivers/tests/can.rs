//! CAN transports end to end: the slcan host against the simulated slcan adapter, over an
//! in-process pipe and over a real pseudo-terminal, with the simulated bus behind it.

use std::time::Duration;

use strapcal_drivers::ErrorKind;
use strapcal_drivers::can::slcan::{SlcanBitrate, SlcanBus, open_slcan};
use strapcal_drivers::can::{CanBus, CanEvent, CanFrame, CanId, SimBus};
use strapcal_drivers::mock::SlcanPtyAdapter;
use strapcal_drivers::mock::slcan_adapter::serve_slcan;

const T: Duration = Duration::from_secs(2);

fn frames() -> Vec<CanFrame> {
    let mut frames = Vec::new();
    for i in 0..50u32 {
        let data: Vec<u8> = (0..(i % 9)).map(|k| (i * 7 + k) as u8).collect();
        let frame = match i % 4 {
            0 => CanFrame::new(CanId::Standard((0x100 + i) as u16), &data),
            1 => CanFrame::new(CanId::Extended(0x1ABC_0000 + i), &data),
            2 => CanFrame::remote(CanId::Standard(0x700 + i as u16), (i % 9) as u8),
            _ => CanFrame::remote(CanId::Extended(i), 0),
        };
        frames.push(frame.unwrap());
    }
    frames
}

/// Frames pass both ways between `host` and a node on `bus`, in order, bit for bit.
async fn both_ways(host: &mut dyn CanBus, bus: &SimBus) {
    let mut peer = bus.node("peer");
    for frame in frames() {
        host.send(&frame).await.unwrap();
        assert_eq!(peer.recv(T).await.unwrap(), Some(CanEvent::Frame(frame)));
    }
    for frame in frames() {
        peer.send(&frame).await.unwrap();
    }
    for frame in frames() {
        assert_eq!(host.recv(T).await.unwrap(), Some(CanEvent::Frame(frame)));
    }
}

#[tokio::test]
async fn slcan_over_an_in_process_pipe() {
    let bus = SimBus::new();
    let (host_end, adapter_end) = tokio::io::duplex(4096);
    tokio::spawn(serve_slcan(adapter_end, bus.node("adapter")));
    let mut host = SlcanBus::open(host_end, SlcanBitrate::MBIT_1, "pipe")
        .await
        .unwrap();
    both_ways(&mut host, &bus).await;
    assert_eq!(host.malformed_lines(), 0);
    host.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slcan_over_a_pty_through_the_serial_stack() {
    let bus = SimBus::new();
    let adapter = SlcanPtyAdapter::start(bus.node("adapter")).unwrap();
    let mut host = open_slcan(adapter.path(), SlcanBitrate::KBIT_500)
        .await
        .unwrap();
    assert!(
        host.describe().starts_with("slcan:/dev/"),
        "{}",
        host.describe()
    );
    both_ways(&mut host, &bus).await;
}

#[tokio::test]
async fn an_adapter_that_refuses_or_says_nothing_is_a_clear_error() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    // Answers every command with BEL.
    let (host_end, mut adapter_end) = tokio::io::duplex(4096);
    tokio::spawn(async move {
        let mut buf = [0u8; 64];
        while let Ok(n @ 1..) = adapter_end.read(&mut buf).await {
            let bells = vec![0x07; buf[..n].iter().filter(|&&b| b == b'\r').count()];
            if adapter_end.write_all(&bells).await.is_err() {
                break;
            }
        }
    });
    let err = SlcanBus::open(host_end, SlcanBitrate::MBIT_1, "bell")
        .await
        .err()
        .unwrap();
    assert_eq!(err.kind(), ErrorKind::Nack, "{err}");
    assert!(err.to_string().contains("S8"), "{err}");

    // Says nothing: a timeout naming the adapter (tokio's paused clock, no wall time).
    tokio::time::pause();
    let (host_end, _silent) = tokio::io::duplex(4096);
    let err = SlcanBus::open(host_end, SlcanBitrate::MBIT_1, "quiet")
        .await
        .err()
        .unwrap();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(err.to_string().contains("quiet"), "{err}");
}

#[tokio::test]
async fn garbage_from_the_adapter_is_counted_and_skipped() {
    use tokio::io::AsyncWriteExt;
    let (host_end, mut adapter_end) = tokio::io::duplex(4096);
    // Answers to C, S8, O, then garbage, then a frame.
    adapter_end
        .write_all(b"\r\r\rt12\rXYZ\r\x00\x01\xFF\rt1232AABB\r")
        .await
        .unwrap();
    let mut host = SlcanBus::open(host_end, SlcanBitrate::MBIT_1, "noisy")
        .await
        .unwrap();
    let frame = CanFrame::standard(0x123, &[0xAA, 0xBB]).unwrap();
    assert_eq!(host.recv(T).await.unwrap(), Some(CanEvent::Frame(frame)));
    assert_eq!(host.malformed_lines(), 3);
    drop(adapter_end);
    let err = host.recv(T).await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Disconnected, "{err}");
}

/// Ingest throughput of the CAN host path, printed, not asserted (run with
/// `cargo test --release -p strapcal-drivers --test can -- --ignored --nocapture`).
#[test]
#[ignore = "benchmark: prints frames/s"]
fn ingest_throughput() {
    use strapcal_drivers::can::canopen::pdo::{TpdoAssembler, encode_set, tpdo_cob_id};
    use strapcal_drivers::can::slcan::{SlcanDecoder, SlcanLine};
    const SETS: usize = 200_000;
    let mut wire = Vec::new();
    let mut frames = 0usize;
    for set in 0..SETS {
        let codes: Vec<i32> = (0..8)
            .map(|c| (set as i32 * 31 + c * 7919) % 8_000_000 - 4_000_000)
            .collect();
        for (k, data) in encode_set(set as u8, &codes) {
            let frame = CanFrame::standard(tpdo_cob_id(k, 5), &data).unwrap();
            SlcanLine::Frame(frame).encode(&mut wire);
            frames += 1;
        }
    }
    let start = std::time::Instant::now();
    let mut decoder = SlcanDecoder::new();
    let mut assembler = TpdoAssembler::new(8);
    let mut lines = Vec::with_capacity(1024);
    let (mut sets, mut sum) = (0usize, 0i64);
    for chunk in wire.chunks(4096) {
        decoder.push(chunk, &mut lines);
        for line in lines.drain(..) {
            if let Ok(SlcanLine::Frame(frame)) = line {
                let k = (frame.id().raw() as usize - 0x185) / 0x100;
                if let Some(codes) = assembler.push(k, frame.data()).unwrap() {
                    sets += 1;
                    sum += codes.iter().map(|&c| i64::from(c)).sum::<i64>();
                }
            }
        }
    }
    let s = start.elapsed().as_secs_f64();
    assert_eq!(sets, SETS);
    println!(
        "slcan text → frames → sample sets: {frames} frames in {s:.3} s = {:.0} frames/s ({:.0} sets/s, checksum {sum}); \
         1 Mbit/s carries at most ~9700 7-byte frames/s",
        frames as f64 / s,
        sets as f64 / s
    );
}
