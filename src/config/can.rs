//! The `[can]` section: how the station speaks CANopen to a block on a CAN bus.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// CANopen settings (docs/protocol.md §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanConfig {
    /// The block's CANopen node id (1–127), unless a selector names one (`,node=N`).
    pub node_id: u8,
    /// Bit rate an slcan adapter is opened at when the selector gives none, bit/s.
    pub bitrate: u32,
    /// How long one SDO response may take, ms.
    pub sdo_timeout_ms: u64,
    /// Longest silence between two heartbeats before the node counts as gone, ms.
    pub heartbeat_timeout_ms: u64,
}

impl Default for CanConfig {
    fn default() -> Self {
        Self {
            node_id: 1,
            bitrate: 500_000,
            sdo_timeout_ms: 500,
            heartbeat_timeout_ms: 500,
        }
    }
}

impl CanConfig {
    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(1..=127).contains(&self.node_id) {
            anyhow::bail!("can.node_id = {} must be in 1..=127", self.node_id);
        }
        if self.sdo_timeout_ms == 0 || self.heartbeat_timeout_ms == 0 {
            anyhow::bail!("can.sdo_timeout_ms and can.heartbeat_timeout_ms must be > 0");
        }
        Ok(())
    }

    /// The SDO timeout.
    pub fn sdo_timeout(&self) -> Duration {
        Duration::from_millis(self.sdo_timeout_ms)
    }

    /// The heartbeat consumer time.
    pub fn heartbeat_timeout(&self) -> Duration {
        Duration::from_millis(self.heartbeat_timeout_ms)
    }
}
