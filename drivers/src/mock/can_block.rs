//! The simulated block on CAN, ready to use: a [`SimBus`] with the block's CANopen node on it,
//! reached in-process ([`can_in_process`]) or through a simulated slcan adapter on a
//! pseudo-terminal ([`SlcanBlockServer`], what `mock-board --can-slcan-pty` serves).

use tokio::task::JoinHandle;

use super::canopen_node::serve_canopen;
use super::device::SimDevice;
use super::slcan_adapter::SlcanPtyAdapter;
use crate::Result;
use crate::can::{CanBoard, CanSettings, SimBus, SimBusNode};

/// The block as CANopen node `node_id` on a fresh simulated bus, and the station's board on
/// it. Needs a tokio runtime; the node task lives as long as the runtime (stop the stream
/// before dropping the board, or a streaming node keeps producing for nobody).
pub async fn can_in_process(
    device: SimDevice,
    node_id: u8,
    settings: CanSettings,
) -> Result<CanBoard<SimBusNode>> {
    let bus = SimBus::new();
    let station = bus.node("station");
    tokio::spawn(serve_canopen(device, node_id, bus.node("block")));
    CanBoard::connect(station, node_id, settings).await
}

/// The block as a CANopen node behind a simulated slcan adapter on a pty, until dropped.
pub struct SlcanBlockServer {
    adapter: SlcanPtyAdapter,
    node: JoinHandle<Result<()>>,
    bus: SimBus,
}

impl SlcanBlockServer {
    /// Serves `device` as node `node_id`. Must be called inside a tokio runtime.
    pub fn start(device: SimDevice, node_id: u8) -> Result<Self> {
        let bus = SimBus::new();
        let adapter = SlcanPtyAdapter::start(bus.node("slcan adapter"))?;
        let node = tokio::spawn(serve_canopen(device, node_id, bus.node("block")));
        Ok(Self { adapter, node, bus })
    }

    /// The path a host opens as an slcan adapter (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        self.adapter.path()
    }

    /// The simulated bus behind the adapter (to add nodes or inject faults).
    pub fn bus(&self) -> &SimBus {
        &self.bus
    }
}

impl Drop for SlcanBlockServer {
    fn drop(&mut self) {
        self.node.abort();
    }
}
