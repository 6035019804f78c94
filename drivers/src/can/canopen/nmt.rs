//! NMT, heartbeat and SYNC (CiA 301 §7.2.8, §7.2.5): node states and the frames that move them.
//!
//! ```text
//! NMT command   COB-ID 0x000  [command, node id (0 = all)]
//!               0x01 start · 0x02 stop · 0x80 pre-operational · 0x81 reset node · 0x82 reset comm
//! heartbeat     COB-ID 0x700 + node  [state]
//!               0x00 boot-up · 0x04 stopped · 0x05 operational · 0x7F pre-operational
//! SYNC          COB-ID 0x080  []  (no counter)
//! ```

use std::time::Duration;

use tokio::time::Instant;

/// COB-ID of NMT commands.
pub const NMT_COB_ID: u16 = 0x000;
/// COB-ID of SYNC.
pub const SYNC_COB_ID: u16 = 0x080;
/// COB-ID base of heartbeats (and boot-up): 0x700 + node id.
pub const HEARTBEAT_BASE: u16 = 0x700;

/// An NMT command (byte 0 of an NMT frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum NmtCommand {
    /// 0x01 start remote node: enter operational.
    Start = 0x01,
    /// 0x02 stop remote node: enter stopped.
    Stop = 0x02,
    /// 0x80 enter pre-operational.
    EnterPreOperational = 0x80,
    /// 0x81 reset node (application and communication).
    ResetNode = 0x81,
    /// 0x82 reset communication.
    ResetCommunication = 0x82,
}

impl NmtCommand {
    /// The command for a wire byte, if it is one.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Start,
            0x02 => Self::Stop,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            _ => return None,
        })
    }

    /// The 2 data bytes of the NMT frame addressing `node_id` (0 = every node).
    pub fn frame_data(self, node_id: u8) -> [u8; 2] {
        [self as u8, node_id]
    }
}

/// A node's NMT state, as its heartbeat reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum NmtState {
    /// 0x00 boot-up (sent once, then pre-operational).
    BootUp = 0x00,
    /// 0x04 stopped: only NMT and heartbeat.
    Stopped = 0x04,
    /// 0x05 operational: PDOs flow.
    Operational = 0x05,
    /// 0x7F pre-operational: SDO, no PDO.
    PreOperational = 0x7F,
}

impl NmtState {
    /// The state for a heartbeat byte (the toggle bit 7 is ignored), if it is one.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code & 0x7F {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            _ => return None,
        })
    }

    /// The state after `command` (reset commands pass through boot-up to pre-operational).
    pub fn after(self, command: NmtCommand) -> Self {
        match command {
            NmtCommand::Start => Self::Operational,
            NmtCommand::Stop => Self::Stopped,
            NmtCommand::EnterPreOperational => Self::PreOperational,
            NmtCommand::ResetNode | NmtCommand::ResetCommunication => Self::BootUp,
        }
    }
}

/// Watches one node's heartbeat: silent for longer than the consumer time means gone.
#[derive(Debug, Clone)]
pub struct HeartbeatConsumer {
    node_id: u8,
    consumer_time: Duration,
    last_seen: Instant,
    state: Option<NmtState>,
}

impl HeartbeatConsumer {
    /// Watches `node_id`, allowing `consumer_time` between heartbeats (CiA 301 0x1016).
    pub fn new(node_id: u8, consumer_time: Duration) -> Self {
        Self {
            node_id,
            consumer_time,
            last_seen: Instant::now(),
            state: None,
        }
    }

    /// Looks at a received frame; returns the node's state if it was its heartbeat.
    pub fn observe(&mut self, cob_id: u32, data: &[u8]) -> Option<NmtState> {
        if cob_id != u32::from(HEARTBEAT_BASE) + u32::from(self.node_id) {
            return None;
        }
        let state = NmtState::from_code(*data.first()?)?;
        self.last_seen = Instant::now();
        self.state = Some(state);
        Some(state)
    }

    /// The last state the node reported.
    pub fn state(&self) -> Option<NmtState> {
        self.state
    }

    /// How long the node has been silent, if longer than the consumer time.
    pub fn silence(&self) -> Option<Duration> {
        let silent = self.last_seen.elapsed();
        (silent > self.consumer_time).then_some(silent)
    }

    /// The consumer time.
    pub fn consumer_time(&self) -> Duration {
        self.consumer_time
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_resets_pass_through_boot_up() {
        for code in 0..=255u8 {
            if let Some(c) = NmtCommand::from_code(code) {
                assert_eq!(c as u8, code);
            }
        }
        assert_eq!(NmtCommand::Start.frame_data(5), [0x01, 5]);
        assert_eq!(NmtState::from_code(0x85), Some(NmtState::Operational));
        assert_eq!(NmtState::from_code(0x06), None);
        let s = NmtState::PreOperational;
        assert_eq!(s.after(NmtCommand::ResetNode), NmtState::BootUp);
        assert_eq!(s.after(NmtCommand::Start), NmtState::Operational);
    }

    #[tokio::test(start_paused = true)]
    async fn a_silent_node_is_detected_after_its_consumer_time() {
        let mut consumer = HeartbeatConsumer::new(5, Duration::from_millis(300));
        assert_eq!(
            consumer.observe(0x705, &[0x7F]),
            Some(NmtState::PreOperational)
        );
        assert_eq!(consumer.observe(0x706, &[0x05]), None);
        tokio::time::advance(Duration::from_millis(200)).await;
        assert!(consumer.silence().is_none());
        consumer.observe(0x705, &[0x05]);
        tokio::time::advance(Duration::from_millis(301)).await;
        assert!(consumer.silence().is_some());
        assert_eq!(consumer.state(), Some(NmtState::Operational));
    }
}
