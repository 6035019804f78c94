//! A simulated multi-channel ADC front end for the statistical tests: known offsets and gains,
//! white Gaussian noise, optional random-walk offset drift and injected steps.
//!
//! Every simulator is seeded from a value the test prints, so a failure can be replayed.

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_procedures::{CycleAccumulator, StageData};

/// A disturbance added to one channel over a range of cycles of one acquisition.
#[derive(Clone, Copy, Debug)]
pub struct Step {
    /// Affected channel.
    pub channel: usize,
    /// Index (in [`Sim::acquisitions`] order) of the acquisition in which it starts.
    pub acquisition: usize,
    /// Cycle within that acquisition at which it starts.
    pub from_cycle: usize,
    /// Acquisitions (counting the first) through whose end it lasts.
    pub acquisitions: usize,
    /// Height, volts.
    pub height_v: f64,
}

/// The simulated block and bench.
pub struct Sim {
    pub rng: SmallRng,
    pub channels: usize,
    pub offsets_v: Vec<f64>,
    pub gains: Vec<f64>,
    pub noise_v: f64,
    /// Standard deviation of the per-cycle random-walk step of each channel's offset, volts.
    pub drift_step_v: f64,
    /// Current drift of each channel's offset, volts.
    pub drift_v: Vec<f64>,
    /// Σ over all simulated cycles of each channel's drift (for its time average).
    pub drift_sum_v: Vec<f64>,
    /// Cycles simulated since the drift average was reset.
    pub drift_cycles: usize,
    /// Acquisitions done so far.
    pub acquisitions: usize,
    pub steps: Vec<Step>,
}

impl Sim {
    /// 8-channel-style block with offsets uniform in ±1 mV and gains 1 ± 0.5 %.
    pub fn new(seed: u64, channels: usize, noise_v: f64) -> Self {
        let mut rng = SmallRng::seed_from_u64(seed);
        let offsets_v = (0..channels)
            .map(|_| rng.random_range(-1e-3..1e-3))
            .collect();
        let gains = (0..channels)
            .map(|_| 1.0 + rng.random_range(-5e-3..5e-3))
            .collect();
        Self {
            rng,
            channels,
            offsets_v,
            gains,
            noise_v,
            drift_step_v: 0.0,
            drift_v: vec![0.0; channels],
            drift_sum_v: vec![0.0; channels],
            drift_cycles: 0,
            acquisitions: 0,
            steps: Vec::new(),
        }
    }

    /// A standard normal draw.
    pub fn normal(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }

    /// Starts averaging the drift afresh (call after the pilot).
    pub fn reset_drift_average(&mut self) {
        self.drift_sum_v.fill(0.0);
        self.drift_cycles = 0;
    }

    /// Time-averaged true offset of `ch` since the last reset, volts.
    pub fn mean_offset_v(&self, ch: usize) -> f64 {
        let drift = if self.drift_cycles == 0 {
            0.0
        } else {
            self.drift_sum_v[ch] / self.drift_cycles as f64
        };
        self.offsets_v[ch] + drift
    }

    /// Acquires `cycles` cycles of `m` samples with every input at `input_v`.
    pub fn acquire(&mut self, input_v: f64, cycles: usize, m: usize) -> StageData {
        let index = self.acquisitions;
        self.acquisitions += 1;
        let mut acc = CycleAccumulator::new(self.channels, m).expect("valid accumulator");
        acc.reserve_cycles(cycles);
        let mut sample = vec![0.0; self.channels];
        let mut level_v = vec![0.0; self.channels];
        for cycle in 0..cycles {
            for (ch, level) in level_v.iter_mut().enumerate() {
                if self.drift_step_v > 0.0 {
                    let step = self.drift_step_v * self.normal();
                    self.drift_v[ch] += step;
                }
                self.drift_sum_v[ch] += self.drift_v[ch];
                let step_v: f64 = self
                    .steps
                    .iter()
                    .filter(|s| s.channel == ch && step_active(s, index, cycle))
                    .map(|s| s.height_v)
                    .sum();
                *level = self.gains[ch] * input_v + self.offsets_v[ch] + self.drift_v[ch] + step_v;
            }
            self.drift_cycles += 1;
            for _ in 0..m {
                for (x, &level) in sample.iter_mut().zip(&level_v) {
                    *x = level + self.noise_v * self.rng.sample::<f64, _>(StandardNormal);
                }
                acc.push(&sample)
                    .expect("finite sample of the right length");
            }
        }
        acc.finish()
    }
}

fn step_active(s: &Step, acquisition: usize, cycle: usize) -> bool {
    (acquisition == s.acquisition && cycle >= s.from_cycle)
        || (acquisition > s.acquisition && acquisition < s.acquisition + s.acquisitions)
}
