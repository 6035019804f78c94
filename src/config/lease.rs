//! The `[lease]` section: how a station keeps its running runs alive in the database.
//!
//! Every running run holds a lease (station host and pid, last heartbeat). The station renews
//! it every `heartbeat_s`; a run whose lease is not renewed for `expiry_s` (its station was
//! killed or crashed) is marked `interrupted` by the next station start (`calibrate`,
//! `serve`). See `src/storage/lease.rs`.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::storage::{DEFAULT_HEARTBEAT_INTERVAL, DEFAULT_LEASE_EXPIRY};

/// Heartbeat interval and expiry of run leases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeaseConfig {
    /// How often the station renews the lease of each of its running runs, s.
    pub heartbeat_s: f64,
    /// How long a lease lasts after a renewal, s; at least twice `heartbeat_s`, so one late
    /// heartbeat does not cost a live run.
    pub expiry_s: f64,
}

impl Default for LeaseConfig {
    fn default() -> Self {
        Self {
            heartbeat_s: DEFAULT_HEARTBEAT_INTERVAL.as_secs_f64(),
            expiry_s: DEFAULT_LEASE_EXPIRY.as_secs_f64(),
        }
    }
}

impl LeaseConfig {
    /// Checks the section: a positive heartbeat (at most an hour) and an expiry of at least
    /// two heartbeats (at most a day).
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(self.heartbeat_s.is_finite() && self.heartbeat_s > 0.0 && self.heartbeat_s <= 3600.0) {
            anyhow::bail!(
                "lease.heartbeat_s = {} must be in (0, 3600] seconds",
                self.heartbeat_s
            );
        }
        if !(self.expiry_s.is_finite()
            && self.expiry_s >= 2.0 * self.heartbeat_s
            && self.expiry_s <= 86400.0)
        {
            anyhow::bail!(
                "lease.expiry_s = {} must be at least twice lease.heartbeat_s ({}) and at most 86400 seconds",
                self.expiry_s,
                self.heartbeat_s
            );
        }
        Ok(())
    }

    /// The heartbeat interval.
    pub fn heartbeat(&self) -> Duration {
        Duration::from_secs_f64(self.heartbeat_s)
    }

    /// The lease expiry.
    pub fn expiry(&self) -> Duration {
        Duration::from_secs_f64(self.expiry_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        assert!(LeaseConfig::default().validate().is_ok());
        let short = LeaseConfig {
            heartbeat_s: 2.0,
            expiry_s: 3.0,
        };
        let err = short.validate().unwrap_err().to_string();
        assert!(err.contains("lease.expiry_s"), "{err}");
        let zero = LeaseConfig {
            heartbeat_s: 0.0,
            expiry_s: 3.0,
        };
        let err = zero.validate().unwrap_err().to_string();
        assert!(err.contains("lease.heartbeat_s"), "{err}");
    }
}
