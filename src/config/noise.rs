//! The `[noise]` section: what the noise characterization procedure records.

use serde::{Deserialize, Serialize};

/// What the noise procedure records: the channels' zero input or the resting sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseInput {
    /// Inputs shorted: the measuring path's own noise.
    Zero,
    /// The sensors of a static block: sensor plus path noise.
    Sensor,
}

/// The noise characterization procedure: one recording, Allan analysis per channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Recording length, s (simulated time on the mock).
    pub duration_s: f64,
    /// Sample rate, Hz.
    pub sample_rate_hz: u32,
    /// Input recorded.
    pub input: NoiseInput,
    /// Samples discarded after the input switch.
    pub settle_samples: usize,
    /// Confidence level of the Allan-deviation intervals, in (0, 1).
    pub confidence: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            duration_s: 60.0,
            sample_rate_hz: 1000,
            input: NoiseInput::Zero,
            settle_samples: 50,
            confidence: 0.95,
        }
    }
}

impl NoiseConfig {
    /// Samples to record: duration × rate.
    pub fn samples(&self) -> usize {
        (self.duration_s * f64::from(self.sample_rate_hz)).round() as usize
    }
}
