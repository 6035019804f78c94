//! Progress reporting of long steps, so the CLI can draw bars and tests can stay quiet.

/// Receives progress of a run's acquisitions.
pub trait Progress: Send + Sync {
    /// A step that will take `total_samples` samples begins.
    fn begin(&self, step: &str, total_samples: u64);
    /// `samples` more samples are done.
    fn advance(&self, samples: u64);
    /// The run ended with `message`.
    fn finish(&self, message: &str);
}

/// Reports nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn begin(&self, _step: &str, _total_samples: u64) {}
    fn advance(&self, _samples: u64) {}
    fn finish(&self, _message: &str) {}
}
