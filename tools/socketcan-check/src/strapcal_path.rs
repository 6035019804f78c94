//! The strapcal checks: strapcal's own SocketCAN transport against the simulated block.
//!
//! The simulated block (`SimDevice`, seeded) runs as a CANopen node on one SocketCAN socket
//! of the interface; the station side is `CanBoard` over a second socket — both are
//! `strapcal_drivers::can::SocketCanBus`, so every frame crosses the kernel's CAN stack. The
//! samples must equal, code for code, what the same seeded block gives over protocol v1 on an
//! in-process pipe (the serial path's framing), and the NVM table must read back bit for bit.

use std::time::Duration;

use strapcal_drivers::can::socketcan::SocketCanBus;
use strapcal_drivers::can::{CanBoard, CanSettings};
use strapcal_drivers::mock::{self, BlockSpec, SimDevice};
use strapcal_drivers::transport::LinkSettings;
use strapcal_drivers::{Board, ChannelCoefficients, InputSource, Sample, SerialNumber};

/// Node id of the simulated block on the bus.
const NODE: u8 = 5;
/// Samples compared per input.
const SAMPLES: usize = 2000;

fn spec() -> Result<BlockSpec, String> {
    let serial = SerialNumber::parse("SB-VCAN-7").map_err(|e| e.to_string())?;
    Ok(BlockSpec::random(7, serial))
}

/// Zero input, then reference input: `SAMPLES` samples each, codes only.
async fn stream(board: &mut dyn Board) -> Result<Vec<Vec<i32>>, String> {
    let e = |what: &str| {
        let what = what.to_owned();
        move |err: strapcal_drivers::Error| format!("{what}: {err}")
    };
    board.configure(1000, 0xFF).await.map_err(e("configure"))?;
    let mut codes = Vec::with_capacity(2 * SAMPLES);
    for input in [InputSource::Zero, InputSource::Reference] {
        board.set_input(0xFF, input).await.map_err(e("set_input"))?;
        board.start_stream().await.map_err(e("start_stream"))?;
        let mut batch: Vec<Sample> = Vec::new();
        while batch.len() < SAMPLES {
            let room = SAMPLES - batch.len();
            board
                .read_samples(&mut batch, room)
                .await
                .map_err(e("read_samples"))?;
        }
        board.stop_stream().await.map_err(e("stop_stream"))?;
        for (i, s) in batch.iter().enumerate() {
            if s.sequence != i as u32 {
                return Err(format!("sample {i} has sequence {}", s.sequence));
            }
        }
        codes.extend(batch.into_iter().map(|s| s.codes));
    }
    Ok(codes)
}

/// Identity, samples equal to the in-process path, NVM round trip — over SocketCAN.
pub async fn check(ifname: &str) -> Result<(), String> {
    let node_bus = SocketCanBus::open(ifname).map_err(|e| format!("block socket: {e}"))?;
    let node = tokio::spawn(mock::canopen_node::serve_canopen(
        SimDevice::new(spec()?),
        NODE,
        node_bus,
    ));
    let station_bus = SocketCanBus::open(ifname).map_err(|e| format!("station socket: {e}"))?;
    let settings = CanSettings {
        sdo_timeout: Duration::from_secs(2),
        sample_timeout: Duration::from_secs(5),
        heartbeat_consumer_time: Duration::from_secs(3),
        sdo_retries: 2,
    };
    let result = async {
        let mut board = CanBoard::connect(station_bus, NODE, settings)
            .await
            .map_err(|e| format!("connect: {e}"))?;
        let identity = board
            .identify()
            .await
            .map_err(|e| format!("identify: {e}"))?;
        if identity.serial.as_str() != "SB-VCAN-7" || identity.channel_count != 8 {
            return Err(format!("identity over SocketCAN: {identity:?}"));
        }
        let over_can = stream(&mut board).await?;
        let mut reference = mock::in_process(SimDevice::new(spec()?), LinkSettings::default());
        let over_pipe = stream(&mut reference).await?;
        if let Some(i) = (0..over_pipe.len()).find(|&i| over_can[i] != over_pipe[i]) {
            return Err(format!(
                "sample {i} differs: {:?} over SocketCAN, {:?} in-process",
                over_can[i], over_pipe[i]
            ));
        }
        let table: Vec<_> = (0..8)
            .map(|i| ChannelCoefficients {
                offset_v: -3.5e-4 + i as f64 * 1e-4,
                gain: 1.0 + i as f64 * 1.5e-4,
            })
            .collect();
        board
            .write_coefficients(&table)
            .await
            .map_err(|e| format!("write_coefficients: {e}"))?;
        let read = board
            .read_coefficients()
            .await
            .map_err(|e| format!("read_coefficients: {e}"))?;
        let bits = |t: &[ChannelCoefficients]| -> Vec<(u64, u64)> {
            t.iter()
                .map(|c| (c.offset_v.to_bits(), c.gain.to_bits()))
                .collect()
        };
        if bits(&read) != bits(&table) {
            return Err(format!("NVM read back {read:?}, wrote {table:?}"));
        }
        let stats = board.link_stats();
        if stats.lost_samples != 0 {
            return Err(format!("lost samples over SocketCAN: {stats:?}"));
        }
        println!(
            "socketcan-check: strapcal path: {} samples equal to in-process, {} frames ok",
            over_can.len(),
            stats.frames_ok
        );
        Ok(())
    }
    .await;
    node.abort();
    result
}
