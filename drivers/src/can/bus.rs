//! The CAN bus trait and an in-process simulated bus with fault injection.
//!
//! [`CanBus`] is what every CAN adapter offers the station: send a frame, receive the next
//! frame or bus error with a timeout. [`SimBus`] connects any number of in-process nodes
//! ([`SimBusNode`]); a frame one node sends reaches every other node (not itself, like a
//! controller with loopback off), in order. A node's receive queue is bounded and senders
//! wait for room, so a fast producer is paced by its slowest listener instead of losing frames.
//!
//! Faults ([`SimFault`]) are planned by frame number (frames counted over the whole bus):
//! drop the nth frame with a given id, an error frame, or bus-off. A frame number names the
//! same frame in every run only as long as every node sends a fixed number of frames before
//! it: a streaming node runs ahead of its listener (up to a full receive queue), so the TPDOs
//! it sends between the host's last needed sample and the stop vary from run to run, and
//! every frame after the first stream shifts by that much. To lose a sample the host reads,
//! drop a TPDO of the first stream (no TPDO precedes it). Error frames and bus-off reach every
//! node wherever they fall, and a send refused after bus-off names it too.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;
use tokio::sync::mpsc;

use super::frame::{BusError, CanEvent, CanFrame};
use crate::{Error, ErrorKind, Result};

/// A CAN interface: frames out, frames and bus errors in.
#[async_trait]
pub trait CanBus: Send {
    /// Queues `frame` for transmission.
    async fn send(&mut self, frame: &CanFrame) -> Result<()>;
    /// The next frame or bus error, or `None` if nothing arrives within `timeout`.
    async fn recv(&mut self, timeout: Duration) -> Result<Option<CanEvent>>;
    /// Where the bus is, for messages (`sim:bus/host`, `slcan:/dev/pts/3`).
    fn describe(&self) -> String;
}

/// A fault the simulated bus injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimFault {
    /// Drop the `nth` (0-based) frame with raw id `id`: no node receives it.
    Drop {
        /// Raw identifier of the frames counted.
        id: u32,
        /// Which of them to drop, 0-based.
        nth: u64,
    },
    /// Every node receives an error frame once `after_frames` frames crossed the bus.
    ErrorFrame {
        /// Frames on the bus before the error frame.
        after_frames: u64,
    },
    /// The bus goes bus-off once `after_frames` frames crossed it: every node receives
    /// [`BusError::BusOff`] and further sends fail.
    BusOff {
        /// Frames on the bus before bus-off.
        after_frames: u64,
    },
}

#[derive(Debug, Default)]
struct Shared {
    nodes: Vec<(usize, mpsc::Sender<CanEvent>)>,
    next_node: usize,
    frames: u64,
    per_id: std::collections::HashMap<u32, u64>,
    faults: Vec<SimFault>,
    dropped: u64,
    bus_off: bool,
}

/// An in-process CAN bus; cheap to clone (all clones are the same bus).
#[derive(Debug, Clone, Default)]
pub struct SimBus {
    shared: Arc<Mutex<Shared>>,
}

/// Receive queue depth of a simulated node, in events.
const QUEUE_DEPTH: usize = 1024;

impl SimBus {
    /// An empty bus.
    pub fn new() -> Self {
        Self::default()
    }

    /// Connects a new node named `name` (for messages).
    pub fn node(&self, name: &str) -> SimBusNode {
        let (tx, rx) = mpsc::channel(QUEUE_DEPTH);
        let mut shared = self.lock();
        let id = shared.next_node;
        shared.next_node += 1;
        shared.nodes.push((id, tx));
        SimBusNode {
            bus: self.clone(),
            id,
            rx,
            name: name.to_owned(),
        }
    }

    /// Plans a fault (see [`SimFault`]).
    pub fn inject(&self, fault: SimFault) {
        self.lock().faults.push(fault);
    }

    /// Frames that crossed the bus so far (dropped ones included).
    pub fn frames_sent(&self) -> u64 {
        self.lock().frames
    }

    /// Frames dropped by planned [`SimFault::Drop`] faults so far.
    pub fn frames_dropped(&self) -> u64 {
        self.lock().dropped
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        // A panicking test thread must not wedge the other nodes: take the data anyway.
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A receiving node: whether it is the sender, and its queue.
type Target = (bool, mpsc::Sender<CanEvent>);

/// One node on a [`SimBus`].
#[derive(Debug)]
pub struct SimBusNode {
    bus: SimBus,
    id: usize,
    rx: mpsc::Receiver<CanEvent>,
    name: String,
}

impl SimBusNode {
    /// Decides what `frame` turns into and who gets it, under the lock.
    fn route(&self, frame: &CanFrame) -> Result<(Vec<CanEvent>, Vec<Target>)> {
        let mut shared = self.bus.lock();
        if shared.bus_off {
            return Err(Error::new(
                ErrorKind::Disconnected,
                // A bus-off controller takes no part in bus traffic: it refuses to send. Named
                // as bus-off, like the error the receiving side sees.
                format!(
                    "{} cannot send {frame}: the controller is bus-off",
                    self.describe()
                ),
            ));
        }
        let number = shared.frames;
        shared.frames += 1;
        let raw = frame.id().raw();
        let nth = {
            let count = shared.per_id.entry(raw).or_insert(0);
            *count += 1;
            *count - 1
        };
        let mut events = Vec::with_capacity(2);
        let dropped = shared.faults.contains(&SimFault::Drop { id: raw, nth });
        if dropped {
            shared.dropped += 1;
        } else {
            events.push(CanEvent::Frame(*frame));
        }
        for fault in &shared.faults {
            match *fault {
                SimFault::ErrorFrame { after_frames } if after_frames == number + 1 => {
                    events.push(CanEvent::Error(BusError::ErrorFrame));
                }
                SimFault::BusOff { after_frames } if after_frames == number + 1 => {
                    events.push(CanEvent::Error(BusError::BusOff));
                }
                _ => {}
            }
        }
        if events.contains(&CanEvent::Error(BusError::BusOff)) {
            shared.bus_off = true;
        }
        // Bus errors are seen by every controller, the sender included; frames are not.
        let targets = shared
            .nodes
            .iter()
            .map(|(id, tx)| (*id == self.id, tx.clone()))
            .collect();
        Ok((events, targets))
    }
}

#[async_trait]
impl CanBus for SimBusNode {
    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        let (events, targets) = self.route(frame)?;
        for (own, tx) in targets {
            for event in &events {
                if own && matches!(event, CanEvent::Frame(_)) {
                    continue;
                }
                // A node that has gone away simply no longer listens.
                let _ = tx.send(*event).await;
            }
        }
        Ok(())
    }

    async fn recv(&mut self, timeout: Duration) -> Result<Option<CanEvent>> {
        // Without a timer when an event is queued or no wait is wanted: tokio's timer has a
        // 1 ms resolution, which would cap a polling node at 1000 frames per second.
        match self.rx.try_recv() {
            Ok(event) => return Ok(Some(event)),
            Err(mpsc::error::TryRecvError::Empty) if timeout.is_zero() => return Ok(None),
            Err(_) => {}
        }
        match tokio::time::timeout(timeout, self.rx.recv()).await {
            Err(_) => Ok(None),
            Ok(Some(event)) => Ok(Some(event)),
            Ok(None) => Err(Error::new(
                ErrorKind::Disconnected,
                format!("{}: the simulated bus is gone", self.describe()),
            )),
        }
    }

    fn describe(&self) -> String {
        format!("sim:bus/{}", self.name)
    }
}

impl Drop for SimBusNode {
    fn drop(&mut self) {
        let id = self.id;
        self.bus.lock().nodes.retain(|(node, _)| *node != id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(200);

    fn frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::standard(id, data).unwrap()
    }

    #[tokio::test]
    async fn frames_reach_every_other_node_in_order() {
        let bus = SimBus::new();
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        let mut c = bus.node("c");
        for i in 0..10u8 {
            a.send(&frame(0x100, &[i])).await.unwrap();
        }
        for node in [&mut b, &mut c] {
            for i in 0..10u8 {
                let event = node.recv(T).await.unwrap();
                assert_eq!(event, Some(CanEvent::Frame(frame(0x100, &[i]))));
            }
        }
        assert_eq!(a.recv(Duration::from_millis(1)).await.unwrap(), None);
        assert_eq!(bus.frames_sent(), 10);
    }

    #[tokio::test]
    async fn planned_faults_drop_error_and_bus_off() {
        let bus = SimBus::new();
        let mut a = bus.node("a");
        let mut b = bus.node("b");
        bus.inject(SimFault::Drop { id: 0x181, nth: 1 });
        bus.inject(SimFault::ErrorFrame { after_frames: 3 });
        bus.inject(SimFault::BusOff { after_frames: 4 });
        for i in 0..4u8 {
            a.send(&frame(0x181, &[i])).await.unwrap();
        }
        let mut got = Vec::new();
        while let Some(event) = b.recv(Duration::from_millis(1)).await.unwrap() {
            got.push(event);
        }
        assert_eq!(
            got,
            [
                CanEvent::Frame(frame(0x181, &[0])),
                CanEvent::Frame(frame(0x181, &[2])),
                CanEvent::Error(BusError::ErrorFrame),
                CanEvent::Frame(frame(0x181, &[3])),
                CanEvent::Error(BusError::BusOff),
            ]
        );
        assert_eq!(
            a.recv(T).await.unwrap(),
            Some(CanEvent::Error(BusError::ErrorFrame))
        );
        let err = a.send(&frame(0x181, &[9])).await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Disconnected);
        assert!(err.to_string().contains("bus-off"), "{err}");
    }
}
