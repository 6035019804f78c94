//! Cycle accumulation: turns a stream of multi-channel samples into per-cycle means.
//!
//! A stage (zero or full-scale) is N cycles of M samples. The cycle means are the
//! observations of the Type A evaluation (GUM 4.2.3): their scatter captures white and
//! non-white (drift, hum) noise alike, whereas the per-sample statistics only see the former.
//! [`CycleAccumulator::push`] sits on the ingest hot path, so it does not allocate: per channel it
//! keeps a shifted running sum and sum of squares for the cycle in progress and folds it into
//! the stage statistics once per completed cycle.

use serde::{Deserialize, Serialize};

use crate::error::{ProcedureError, Result};
use crate::stats::RunningStats;

/// Collects samples of one stage for all channels and splits them into cycles.
#[derive(Clone, Debug)]
pub struct CycleAccumulator {
    samples_per_cycle: usize,
    /// Samples received in the cycle in progress.
    in_cycle: usize,
    /// Samples received in the stage (for error messages).
    samples_pushed: usize,
    /// Per channel: shift k (first sample of the cycle in progress).
    shift_v: Vec<f64>,
    /// Per channel: Σ(x − k) over the cycle in progress.
    sum_v: Vec<f64>,
    /// Per channel: Σ(x − k)² over the cycle in progress.
    sum_sq_v2: Vec<f64>,
    cycle_means_v: Vec<Vec<f64>>,
    sample_stats: Vec<RunningStats>,
}

impl CycleAccumulator {
    /// An accumulator for `channels` channels and cycles of `samples_per_cycle` samples.
    ///
    /// Errors if either is zero.
    pub fn new(channels: usize, samples_per_cycle: usize) -> Result<Self> {
        if channels == 0 {
            return Err(ProcedureError::Empty { what: "channels" });
        }
        if samples_per_cycle == 0 {
            return Err(ProcedureError::InvalidArgument {
                field: "samples_per_cycle",
                reason: "must be at least 1",
            });
        }
        Ok(Self {
            samples_per_cycle,
            in_cycle: 0,
            samples_pushed: 0,
            shift_v: vec![0.0; channels],
            sum_v: vec![0.0; channels],
            sum_sq_v2: vec![0.0; channels],
            cycle_means_v: vec![Vec::new(); channels],
            sample_stats: vec![RunningStats::new(); channels],
        })
    }

    /// Reserves room for `cycles` cycle means per channel, so that not even the amortised
    /// growth of the cycle-mean vectors allocates during the stage.
    pub fn reserve_cycles(&mut self, cycles: usize) {
        for means in &mut self.cycle_means_v {
            means.reserve(cycles);
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.shift_v.len()
    }

    /// Adds one multi-channel sample (`volts[ch]`, nominal volts).
    ///
    /// Errors, without changing the accumulator, if the length differs from the channel count
    /// or a value is not finite.
    pub fn push(&mut self, volts: &[f64]) -> Result<()> {
        if volts.len() != self.channels() {
            return Err(ProcedureError::ChannelCountMismatch {
                what: "sample",
                expected: self.channels(),
                got: volts.len(),
            });
        }
        if let Some(channel) = volts.iter().position(|v| !v.is_finite()) {
            return Err(ProcedureError::NonFinite {
                what: "sample",
                channel,
                index: Some(self.samples_pushed),
            });
        }
        if self.in_cycle == 0 {
            self.shift_v.copy_from_slice(volts);
            self.sum_v.fill(0.0);
            self.sum_sq_v2.fill(0.0);
        } else {
            let lanes = self.sum_v.iter_mut().zip(self.sum_sq_v2.iter_mut());
            for ((&x, &k), (s1, s2)) in volts.iter().zip(&self.shift_v).zip(lanes) {
                let d = x - k;
                *s1 += d;
                *s2 += d * d;
            }
        }
        self.in_cycle += 1;
        self.samples_pushed += 1;
        if self.in_cycle == self.samples_per_cycle {
            self.close_cycle();
        }
        Ok(())
    }

    /// Folds the completed cycle into the per-channel results.
    fn close_cycle(&mut self) {
        let m = self.samples_per_cycle as f64;
        for ch in 0..self.channels() {
            let s1 = self.sum_v[ch];
            // Shifted sums: x̄ = k + Σd/M, Σ(x − x̄)² = Σd² − (Σd)²/M (exact algebra; the shift
            // keeps d at noise scale so the subtraction does not cancel catastrophically).
            let mean_v = self.shift_v[ch] + s1 / m;
            let m2 = (self.sum_sq_v2[ch] - s1 * s1 / m).max(0.0);
            self.cycle_means_v[ch].push(mean_v);
            let cycle = RunningStats::from_parts(self.samples_per_cycle as u64, mean_v, m2);
            self.sample_stats[ch].merge(&cycle);
        }
        self.in_cycle = 0;
    }

    /// Number of complete cycles so far.
    pub fn complete_cycles(&self) -> usize {
        self.cycle_means_v[0].len()
    }

    /// Ends the stage. A trailing partial cycle is dropped (from the cycle means and from the
    /// sample statistics alike).
    pub fn finish(self) -> StageData {
        StageData {
            samples_per_cycle: self.samples_per_cycle,
            cycle_means_v: self.cycle_means_v,
            sample_stats: self.sample_stats,
        }
    }
}

/// The result of one stage: cycle means and sample statistics per channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageData {
    /// M, samples per cycle.
    pub samples_per_cycle: usize,
    /// Cycle means, `[channel][cycle]`, volts.
    pub cycle_means_v: Vec<Vec<f64>>,
    /// Per channel, statistics of all samples in complete cycles, volts.
    pub sample_stats: Vec<RunningStats>,
}

impl StageData {
    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.cycle_means_v.len()
    }

    /// Number of complete cycles (of channel 0; [`validate`](Self::validate) checks all
    /// channels agree).
    pub fn cycles(&self) -> usize {
        self.cycle_means_v.first().map_or(0, Vec::len)
    }

    /// Mean of channel `ch`'s cycle means, x̄ = (1/N)·Σ x̄_c (GUM 4.2.1, eq. 3), volts.
    ///
    /// `None` if the channel does not exist or has no cycle.
    pub fn mean_v(&self, ch: usize) -> Option<f64> {
        let means = self.cycle_means_v.get(ch)?;
        if means.is_empty() {
            return None;
        }
        Some(means.iter().sum::<f64>() / means.len() as f64)
    }

    /// Type A standard uncertainty of [`mean_v`](Self::mean_v): u = s(x̄_c)/√N, the
    /// experimental standard deviation of the mean of the N cycle means (GUM 4.2.3), volts.
    ///
    /// `None` if the channel does not exist or has fewer than 2 cycles (no scatter to
    /// evaluate, so no honest uncertainty).
    pub fn mean_u_v(&self, ch: usize) -> Option<f64> {
        let stats = self.cycle_stats(ch)?;
        (stats.count() >= 2).then(|| stats.std_error())
    }

    /// Statistics of channel `ch`'s cycle means; `None` if the channel does not exist.
    pub fn cycle_stats(&self, ch: usize) -> Option<RunningStats> {
        let mut stats = RunningStats::new();
        self.cycle_means_v
            .get(ch)?
            .iter()
            .for_each(|&x| stats.push(x));
        Some(stats)
    }

    /// Checks that the data is usable: at least one channel, one `sample_stats` entry per
    /// channel, the same number (≥ `min_cycles`) of cycles on every channel, finite values.
    /// `stage` names the stage in error messages ("zero stage", "pilot", ...).
    pub fn validate(&self, stage: &'static str, min_cycles: usize) -> Result<()> {
        if self.channels() == 0 {
            return Err(ProcedureError::Empty {
                what: "stage channels",
            });
        }
        if self.sample_stats.len() != self.channels() {
            return Err(ProcedureError::ChannelCountMismatch {
                what: "stage sample_stats",
                expected: self.channels(),
                got: self.sample_stats.len(),
            });
        }
        if self.samples_per_cycle == 0 {
            return Err(ProcedureError::InvalidArgument {
                field: "samples_per_cycle",
                reason: "must be at least 1",
            });
        }
        let cycles = self.cycles();
        for (channel, means) in self.cycle_means_v.iter().enumerate() {
            if means.len() < min_cycles || means.len() != cycles {
                return Err(ProcedureError::TooFewCycles {
                    stage,
                    channel,
                    cycles: means.len(),
                    required: min_cycles.max(cycles),
                });
            }
            if let Some(index) = means.iter().position(|v| !v.is_finite()) {
                return Err(ProcedureError::NonFinite {
                    what: "cycle mean",
                    channel,
                    index: Some(index),
                });
            }
            let s = &self.sample_stats[channel];
            if !s.mean().is_finite() || !s.variance().is_finite() {
                return Err(ProcedureError::NonFinite {
                    what: "sample statistics",
                    channel,
                    index: None,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_into_cycles_and_drops_partial_cycle() {
        let mut acc = CycleAccumulator::new(2, 3).unwrap();
        // Channel 0: 1,2,3 | 4,5,6 | 7 (partial). Channel 1: constant 10.
        for i in 1..=7 {
            acc.push(&[i as f64, 10.0]).unwrap();
        }
        assert_eq!(acc.complete_cycles(), 2);
        let data = acc.finish();
        assert_eq!(data.channels(), 2);
        assert_eq!(data.cycles(), 2);
        assert_eq!(data.samples_per_cycle, 3);
        assert_eq!(data.cycle_means_v[0], vec![2.0, 5.0]);
        assert_eq!(data.cycle_means_v[1], vec![10.0, 10.0]);
        assert_eq!(data.mean_v(0), Some(3.5));
        // s(2, 5) = 2.1213, /√2 = 1.5.
        assert!((data.mean_u_v(0).unwrap() - 1.5).abs() < 1e-12);
        assert_eq!(data.mean_u_v(1), Some(0.0));
        // Sample stats cover 1..=6 only (the partial cycle's 7 is dropped).
        assert_eq!(data.sample_stats[0].count(), 6);
        assert!((data.sample_stats[0].mean() - 3.5).abs() < 1e-12);
        assert!((data.sample_stats[0].variance() - 3.5).abs() < 1e-12);
        assert_eq!(data.sample_stats[1].variance(), 0.0);
        assert_eq!(data.mean_v(2), None);
        data.validate("test stage", 2).unwrap();
    }

    #[test]
    fn sample_stats_match_welford_on_offset_data() {
        let mut acc = CycleAccumulator::new(1, 4).unwrap();
        let mut reference = RunningStats::new();
        for i in 0..400 {
            let x = 10.0 + 1e-5 * ((i * 37 % 11) as f64 - 5.0) + 1e-7 * i as f64;
            acc.push(&[x]).unwrap();
            reference.push(x);
        }
        let data = acc.finish();
        assert_eq!(data.cycles(), 100);
        let s = data.sample_stats[0];
        assert_eq!(s.count(), 400);
        assert!((s.mean() - reference.mean()).abs() < 1e-13);
        assert!((s.variance() / reference.variance() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_input_without_changing_state() {
        assert!(matches!(
            CycleAccumulator::new(0, 3),
            Err(ProcedureError::Empty { .. })
        ));
        assert!(CycleAccumulator::new(2, 0).is_err());
        let mut acc = CycleAccumulator::new(2, 2).unwrap();
        acc.push(&[1.0, 1.0]).unwrap();
        let err = acc.push(&[1.0]).unwrap_err();
        assert!(matches!(
            err,
            ProcedureError::ChannelCountMismatch {
                expected: 2,
                got: 1,
                ..
            }
        ));
        let err = acc.push(&[1.0, f64::NAN]).unwrap_err();
        assert!(matches!(err, ProcedureError::NonFinite { channel: 1, .. }));
        assert_eq!(err.to_string(), "channel 1: non-finite sample #1");
        acc.push(&[3.0, 3.0]).unwrap();
        assert_eq!(acc.finish().cycle_means_v, vec![vec![2.0], vec![2.0]]);
    }

    #[test]
    fn validate_reports_short_and_ragged_stages() {
        let acc = CycleAccumulator::new(3, 5).unwrap();
        let err = acc.finish().validate("zero stage", 2).unwrap_err();
        assert_eq!(
            err.to_string(),
            "channel 0: 0 complete cycle(s) in zero stage, need at least 2"
        );
        let ragged = StageData {
            samples_per_cycle: 1,
            cycle_means_v: vec![vec![1.0, 2.0], vec![1.0]],
            sample_stats: vec![RunningStats::new(); 2],
        };
        assert!(matches!(
            ragged.validate("pilot", 2),
            Err(ProcedureError::TooFewCycles { channel: 1, .. })
        ));
        let nan = StageData {
            samples_per_cycle: 1,
            cycle_means_v: vec![vec![1.0, f64::NAN]],
            sample_stats: vec![RunningStats::new()],
        };
        assert!(matches!(
            nan.validate("pilot", 2),
            Err(ProcedureError::NonFinite { index: Some(1), .. })
        ));
    }
}
