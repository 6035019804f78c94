//! Progress reporting of long steps, so the CLI can draw bars, the browser panel can follow a
//! run live (`src/panel/`) and tests can stay quiet.

use std::sync::Arc;

use crate::storage::RunEvent;

/// Receives progress of a run's acquisitions.
pub trait Progress: Send + Sync {
    /// A step that will take `total_samples` samples begins.
    fn begin(&self, step: &str, total_samples: u64);
    /// `samples` more samples are done.
    fn advance(&self, samples: u64);
    /// The run ended with `message`.
    fn finish(&self, message: &str);
    /// A batch of samples arrived; `volts` is its last kept sample, nominal volts, one per
    /// channel of `channels` (called once per batch, after [`Progress::advance`]).
    fn observe(&self, _channels: &[String], _volts: &[f64]) {}
    /// The board identified as `serial` and its run was stored as `run_id` (`running`).
    fn run_begun(&self, _serial: &str, _run_id: i64) {}
    /// Where the run's events (warnings, repeats, rejected stages) are sent as they happen.
    fn event_tap(&self) -> EventTap {
        EventTap::default()
    }
}

/// Reports nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn begin(&self, _step: &str, _total_samples: u64) {}
    fn advance(&self, _samples: u64) {}
    fn finish(&self, _message: &str) {}
}

/// Hears of one event.
pub type EventListener = Arc<dyn Fn(&RunEvent) + Send + Sync>;

/// A listener for a run's events as they are recorded (none by default).
#[derive(Clone, Default)]
pub struct EventTap(Option<EventListener>);

impl EventTap {
    /// Sends every event to `listener`.
    pub fn new(listener: EventListener) -> Self {
        Self(Some(listener))
    }

    /// Hands `event` to the listener, if any.
    pub fn send(&self, event: &RunEvent) {
        if let Some(listener) = &self.0 {
            listener(event);
        }
    }
}

impl std::fmt::Debug for EventTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "EventTap(listening)"
        } else {
            "EventTap(none)"
        })
    }
}
