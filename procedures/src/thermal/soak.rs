//! Soak detection: is the block at a stable temperature, with its biases no longer moving?
//! Decided from the data, not a fixed waiting time.
//!
//! [`SoakDetector`] is fed samples (time, block temperature, bias proxies such as the
//! averaged accelerometer and gyro outputs) in time order, at up to 100 Hz for hours.
//! Samples are decimated into fixed-width bins (`window_s / bins` wide: a count, the sum of
//! times and of each quantity), so a push is O(1) and memory holds at most `bins` closed
//! bins. When a bin closes, a straight line is fitted by ordinary least squares to the bin
//! means of the last `window_s` (S1):
//!
//! ```text
//!     slope = Σ(t_b − t̄)(y_b − ȳ) / Σ(t_b − t̄)²,   u_slope = s/√Σ(t_b − t̄)²,
//!     s² = Σ residual_b² / (B − 2)
//! ```
//!
//! u from the bin means' residual scatter covers noise correlated over less than a bin
//! (chamber regulation) and the window's curvature, which the per-sample scatter would not.
//!
//! Rule (S2): a trend is within its limit when |slope| + 2·u_slope < limit (k = 2: the
//! trend is below the limit with ≈ 97.7 % confidence, one-sided), all per minute. The block is
//! soaked when the window is full (at least `window_s` of data and ¾ of its bins populated),
//! the temperature rate and every bias trend are within, and this has held continuously
//! for `min_soak_s`. If a later window fails, the status goes back to settling. The fitted
//! slope is the window's average rate, which lags the instantaneous rate of a decaying
//! approach: the detector errs on the late side.

use crate::error::{ProcedureError, Result};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The coverage factor of rule (S2).
pub const SOAK_MARGIN_K: f64 = 2.0;

/// The detector's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SoakConfig {
    /// Length of the sliding window, s.
    pub window_s: f64,
    /// Bins across the window (≥ 4); the bin width is `window_s / bins`.
    pub bins: usize,
    /// Limit on |dT/dt|, °C/min.
    pub max_rate_c_per_min: f64,
    /// Limit on each bias proxy's |trend|, in the proxy's unit per minute; its length is the
    /// number of proxies every sample must carry.
    pub max_bias_trend_per_min: Vec<f64>,
    /// How long rule (S2) must hold before the status is soaked, s (≥ 0).
    pub min_soak_s: f64,
}

/// One fitted trend against its limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trend {
    /// The window's slope, per minute.
    pub rate_per_min: f64,
    /// Its standard uncertainty, per minute.
    pub u_rate_per_min: f64,
    /// The limit, per minute.
    pub limit_per_min: f64,
    /// |rate| + 2·u < limit (S2).
    pub within: bool,
}

/// The temperature's and every proxy's trend over the current window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SoakTrends {
    /// dT/dt, °C/min.
    pub temperature: Trend,
    /// Each proxy's trend, in the order of the samples.
    pub biases: Vec<Trend>,
}

impl SoakTrends {
    /// Every trend within its limit.
    pub fn all_within(&self) -> bool {
        self.temperature.within && self.biases.iter().all(|b| b.within)
    }
}

/// Where the detector stands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum SoakStatus {
    /// Not yet a full window of data.
    Filling {
        /// Data so far, s.
        elapsed_s: f64,
        /// Needed, s.
        window_s: f64,
    },
    /// A full window, but some trend is not within its limit.
    Settling {
        /// The trends.
        trends: SoakTrends,
    },
    /// Every trend within, for less than `min_soak_s` so far.
    Holding {
        /// The trends.
        trends: SoakTrends,
        /// How long rule (S2) has held, s.
        held_s: f64,
        /// How long it must hold, s.
        min_soak_s: f64,
    },
    /// Soaked.
    Soaked {
        /// The trends.
        trends: SoakTrends,
        /// Since when rule (S2) has held (the time of the first window that passed), s.
        since_s: f64,
    },
}

/// One closed bin: its mean time (relative to the first sample) and mean of each quantity
/// (temperature first, then the proxies).
#[derive(Clone, Debug)]
struct Bin {
    index: i64,
    t_mean_s: f64,
    means: Vec<f64>,
}

/// The streaming soak detector (module docs: S1, S2).
#[derive(Clone, Debug)]
pub struct SoakDetector {
    config: SoakConfig,
    bin_s: f64,
    origin_s: Option<f64>,
    last_s: f64,
    samples: usize,
    current: i64,
    count: u64,
    sum_t_s: f64,
    sums: Vec<f64>,
    closed: VecDeque<Bin>,
    held_since_s: Option<f64>,
    status: SoakStatus,
}

impl SoakDetector {
    /// A detector with `config` (window and limits finite and > 0, bins ≥ 4, min_soak_s ≥ 0).
    pub fn new(config: SoakConfig) -> Result<Self> {
        let invalid = |field, reason| Err(ProcedureError::InvalidArgument { field, reason });
        if !(config.window_s.is_finite() && config.window_s > 0.0) {
            return invalid("window_s", "must be finite and > 0");
        }
        if config.bins < 4 {
            return invalid("bins", "need at least 4 bins across the window");
        }
        if !(config.max_rate_c_per_min.is_finite() && config.max_rate_c_per_min > 0.0) {
            return invalid("max_rate_c_per_min", "must be finite and > 0");
        }
        if !config
            .max_bias_trend_per_min
            .iter()
            .all(|l| l.is_finite() && *l > 0.0)
        {
            return invalid(
                "max_bias_trend_per_min",
                "every limit must be finite and > 0",
            );
        }
        if !(config.min_soak_s.is_finite() && config.min_soak_s >= 0.0) {
            return invalid("min_soak_s", "must be finite and ≥ 0");
        }
        let m = 1 + config.max_bias_trend_per_min.len();
        Ok(SoakDetector {
            bin_s: config.window_s / config.bins as f64,
            status: SoakStatus::Filling {
                elapsed_s: 0.0,
                window_s: config.window_s,
            },
            closed: VecDeque::with_capacity(config.bins + 1),
            sums: vec![0.0; m],
            config,
            origin_s: None,
            last_s: f64::NEG_INFINITY,
            samples: 0,
            current: 0,
            count: 0,
            sum_t_s: 0.0,
            held_since_s: None,
        })
    }

    /// The current status (updated when a bin closes).
    pub fn status(&self) -> &SoakStatus {
        &self.status
    }

    /// Closed bins held (≤ `bins`: the memory bound).
    pub fn bins_held(&self) -> usize {
        self.closed.len()
    }

    /// Adds one sample. Errors (the sample is then ignored): a non-finite value, a time
    /// earlier than the previous sample's, a proxy count other than the configured one;
    /// each names the sample's 0-based index.
    pub fn push(&mut self, time_s: f64, temperature_c: f64, biases: &[f64]) -> Result<&SoakStatus> {
        let index = self.samples;
        let bad = |quantity, reason: &str| ProcedureError::InvalidEntry {
            what: "soak sample",
            index,
            quantity,
            reason: reason.into(),
        };
        if !time_s.is_finite() {
            return Err(bad("time_s", "not finite"));
        }
        if time_s < self.last_s {
            return Err(bad("time_s", "earlier than the previous sample"));
        }
        if !temperature_c.is_finite() {
            return Err(bad("temperature_c", "not finite"));
        }
        if biases.len() + 1 != self.sums.len() {
            return Err(bad(
                "bias proxies",
                "count differs from max_bias_trend_per_min",
            ));
        }
        if !biases.iter().all(|b| b.is_finite()) {
            return Err(bad("bias proxies", "a proxy is not finite"));
        }
        self.samples += 1;
        self.last_s = time_s;
        let origin = *self.origin_s.get_or_insert(time_s);
        let rel = time_s - origin;
        let idx = (rel / self.bin_s).floor() as i64;
        if idx > self.current {
            self.close_bin(rel);
            self.current = idx;
        }
        self.count += 1;
        self.sum_t_s += rel;
        self.sums[0] += temperature_c;
        for (s, b) in self.sums[1..].iter_mut().zip(biases) {
            *s += b;
        }
        Ok(&self.status)
    }

    /// Closes the current bin and re-evaluates the window; `now_rel_s` is the new sample's
    /// time relative to the first.
    fn close_bin(&mut self, now_rel_s: f64) {
        if self.count > 0 {
            let c = self.count as f64;
            self.closed.push_back(Bin {
                index: self.current,
                t_mean_s: self.sum_t_s / c,
                means: self.sums.iter().map(|s| s / c).collect(),
            });
        }
        self.count = 0;
        self.sum_t_s = 0.0;
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        let oldest = self.current - self.config.bins as i64 + 1;
        while self.closed.front().is_some_and(|b| b.index < oldest) {
            self.closed.pop_front();
        }
        let end_s = (self.current + 1) as f64 * self.bin_s;
        let populated = self.closed.len();
        if end_s < self.config.window_s - 1e-9 * self.bin_s
            || 4 * populated < 3 * self.config.bins
            || populated < 3
        {
            self.held_since_s = None;
            self.status = SoakStatus::Filling {
                elapsed_s: end_s.min(self.config.window_s),
                window_s: self.config.window_s,
            };
            return;
        }
        let origin = self.origin_s.unwrap_or(0.0);
        let trends = self.trends();
        if trends.all_within() {
            let since = *self.held_since_s.get_or_insert(origin + end_s);
            let held = origin + now_rel_s.max(end_s) - since;
            self.status = if held >= self.config.min_soak_s {
                SoakStatus::Soaked {
                    trends,
                    since_s: since,
                }
            } else {
                SoakStatus::Holding {
                    trends,
                    held_s: held,
                    min_soak_s: self.config.min_soak_s,
                }
            };
        } else {
            self.held_since_s = None;
            self.status = SoakStatus::Settling { trends };
        }
    }

    /// (S1) on the closed bins, (S2) against the limits.
    fn trends(&self) -> SoakTrends {
        let b = self.closed.len() as f64;
        let t_bar = self.closed.iter().map(|x| x.t_mean_s).sum::<f64>() / b;
        let sxx: f64 = self
            .closed
            .iter()
            .map(|x| (x.t_mean_s - t_bar).powi(2))
            .sum();
        let line = |q: usize, limit: f64| {
            let y_bar = self.closed.iter().map(|x| x.means[q]).sum::<f64>() / b;
            let sxy: f64 = self
                .closed
                .iter()
                .map(|x| (x.t_mean_s - t_bar) * (x.means[q] - y_bar))
                .sum();
            let slope = sxy / sxx;
            let ss: f64 = self
                .closed
                .iter()
                .map(|x| (x.means[q] - y_bar - slope * (x.t_mean_s - t_bar)).powi(2))
                .sum();
            let u = (ss / (b - 2.0) / sxx).sqrt();
            let (rate, u_rate) = (slope * 60.0, u * 60.0);
            Trend {
                rate_per_min: rate,
                u_rate_per_min: u_rate,
                limit_per_min: limit,
                within: rate.abs() + SOAK_MARGIN_K * u_rate < limit,
            }
        };
        SoakTrends {
            temperature: line(0, self.config.max_rate_c_per_min),
            biases: self
                .config
                .max_bias_trend_per_min
                .iter()
                .enumerate()
                .map(|(i, &l)| line(i + 1, l))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::prelude::*;
    use rand_distr::StandardNormal;

    fn config(bias_limits: Vec<f64>) -> SoakConfig {
        SoakConfig {
            window_s: 600.0,
            bins: 30,
            max_rate_c_per_min: 0.05,
            max_bias_trend_per_min: bias_limits,
            min_soak_s: 120.0,
        }
    }

    /// Runs `temp(t)` and `bias(t)` at 10 Hz with noise for `duration_s`; returns the first
    /// time the status was soaked.
    fn run(
        seed: u64,
        duration_s: f64,
        temp: impl Fn(f64) -> f64,
        bias: impl Fn(f64) -> f64,
        bias_limit: f64,
    ) -> Option<f64> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut det = SoakDetector::new(config(vec![bias_limit])).unwrap();
        let steps = (duration_s * 10.0) as usize;
        for i in 0..steps {
            let t = i as f64 * 0.1;
            let e1: f64 = rng.sample(StandardNormal);
            let e2: f64 = rng.sample(StandardNormal);
            let st = det
                .push(t, temp(t) + 0.02 * e1, &[bias(t) + 1e-3 * e2])
                .unwrap();
            if matches!(st, SoakStatus::Soaked { .. }) {
                return Some(t);
            }
            assert!(det.bins_held() <= 30);
        }
        None
    }

    #[test]
    fn a_first_order_approach_is_declared_only_below_the_rate_limit_and_in_time() {
        // T = T_end + ΔT·e^(−t/τ): rate ΔT/τ·e^(−t/τ) = 2 °C/min·e^(−t/τ); 0.05 °C/min at
        // t = τ·ln 40 = 2213 s.
        let (dt, tau) = (20.0, 600.0);
        let rate = |t: f64| dt / tau * (-t / tau).exp() * 60.0;
        let cross = tau * 40f64.ln();
        for seed in 0..12 {
            let at = run(
                seed,
                6000.0,
                |t| 25.0 + dt * (-t / tau).exp(),
                |t| 1e-3 * dt * (-t / tau).exp(),
                0.01,
            )
            .expect("soaked within 6000 s");
            assert!(
                rate(at) < 0.05,
                "seed {seed}: soaked at {at} s, rate {}",
                rate(at)
            );
            // A window (600 s) of lag plus the hold (120 s) and a 10-minute allowance.
            assert!(at < cross + 600.0 + 120.0 + 600.0, "seed {seed}: {at} s");
            assert!(at > cross, "seed {seed}: {at} s");
        }
    }

    #[test]
    fn a_ramp_faster_than_the_limit_is_never_soaked() {
        for seed in 0..5 {
            let at = run(seed, 10_800.0, |t| -40.0 + 0.06 / 60.0 * t, |_| 0.0, 0.01);
            assert_eq!(at, None, "seed {seed}");
        }
    }

    #[test]
    fn a_drifting_bias_keeps_it_unsoaked() {
        // Temperature flat, the proxy drifting 6e-4 per minute against a 3e-4 limit.
        let at = run(3, 7200.0, |_| 25.0, |t| 1e-5 * t, 3e-4);
        assert_eq!(at, None);
        // The same proxy without the drift soaks.
        assert!(run(3, 7200.0, |_| 25.0, |_| 0.0, 3e-4).is_some());
    }

    #[test]
    fn bad_samples_are_named() {
        let mut det = SoakDetector::new(config(vec![1.0])).unwrap();
        det.push(0.0, 20.0, &[0.0]).unwrap();
        let e = det.push(1.0, f64::NAN, &[0.0]).unwrap_err();
        assert!(e.to_string().contains("soak sample #1") && e.to_string().contains("temperature"));
        let e = det.push(-1.0, 20.0, &[0.0]).unwrap_err();
        assert!(e.to_string().contains("time_s"), "{e}");
        let e = det.push(2.0, 20.0, &[0.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("bias proxies"), "{e}");
        assert!(
            SoakDetector::new(SoakConfig {
                bins: 2,
                ..config(vec![])
            })
            .is_err()
        );
        assert!(matches!(det.status(), SoakStatus::Filling { .. }));
    }
}
