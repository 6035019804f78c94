//! The scatter of a rate segment after its expected signal: what the motion test and the
//! segment's uncertainty must use while the table turns.
//!
//! On a table turning at ω about a vertical block axis, the horizontal Earth rate
//! U·cos φ turns in the block frame at −ω: the two gyros across the table axis see a
//! sinusoid of that amplitude at the table frequency (variance (U·cos φ)²/2, ≈ 50 (°/h)² at
//! 48°, far above the simulated gyros' 0.04–0.4 (°/h)² per sample), and a table's wobble puts
//! a sinusoid at the same frequency on the accelerometers across the axis. So per axis the
//! samples are fitted by least squares with the expected signal, a constant plus a sinusoid
//! of unknown amplitude and phase at the commanded table rate,
//!
//! ```text
//!     y_k = c + a·cos(k·Δθ) + b·sin(k·Δθ) + e_k,     Δθ = |ω|/f_s  (table angle per sample)
//! ```
//!
//! and the residual scatter takes the place of the raw sample variance. The noise reference
//! of the motion test is the scatter of static steps about their own means, over a dwell
//! (`sensors.dwell_s`); a rate step lasts much longer (a whole revolution: 36 s at 10 °/s),
//! and a random walk or flicker adds more variance about the mean of a long segment than of
//! a short one. So the residuals are taken about their own straight line within windows of
//! the static dwell's length (J windows, line ê_j(k) = ē_j + β_j·(k − k̄_j)):
//! s² = Σ_j Σ_k∈j (e_k − ê_j(k))²/(n − 2J − 2), and (n − 2J − 2)·s²/σ² is χ² with
//! n − 2J − 2 degrees of freedom when the table turns steadily
//! (`super::stillness::detect_motion`). The line, not only the mean: during a temperature
//! ramp the scale factor drifts, and at a large table rate a drift of a few ppm over a
//! window is a ramp of the reading comparable to the noise of a good gyro (0.5 °C/min,
//! 100 ppm/°C, 50 °/s: 0.3 °/h over a 2-s window, against 0.2–0.6 °/h of noise per
//! sample). A drift linear over a window is not motion. Over whole revolutions the
//! regressors are orthogonal to the constant, so the segment mean is the plain mean and its
//! standard uncertainty s/√n with s the residual standard deviation (the sinusoid is signal,
//! not noise, and it averages out). The sums are streamed (constant memory), each axis
//! centred on its first sample so that a large table rate does not cancel digits.

use nalgebra::{Matrix3, Vector3};

use super::earth::Site;

use crate::stats::RunningStats;

/// The scatter of one axis: a variance and its degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scatter {
    /// Degrees of freedom of `variance` (n − 1 raw, n − 3 after the sinusoid).
    pub dof: f64,
    /// Per-sample variance, unit².
    pub variance: f64,
}

impl Scatter {
    /// The raw sample variance of `stats` (n − 1 degrees of freedom).
    pub fn of(stats: &RunningStats) -> Self {
        Self {
            dof: stats.count().saturating_sub(1) as f64,
            variance: stats.variance(),
        }
    }
}

/// Streamed least squares of six axes on (1, cos kΔθ, sin kΔθ) (module docs).
#[derive(Debug, Clone)]
pub struct SinusoidFit {
    step_rad: f64,
    window: u64,
    n: u64,
    // Σ of x xᵀ for x = (1, cos, sin), shared by the axes.
    xx: Matrix3<f64>,
    // Per axis: the centring value, Σ x·y and Σ y² of y − centre.
    centre: [f64; 6],
    xy: [Vector3<f64>; 6],
    yy: [f64; 6],
    // Per window: its sample count, Σ x, Σ t·x, and per axis Σ (y − centre) and
    // Σ t·(y − centre), t the sample's index within its window.
    windows: Vec<Window>,
}

#[derive(Debug, Clone)]
struct Window {
    n: u64,
    x: Vector3<f64>,
    tx: Vector3<f64>,
    y: [f64; 6],
    ty: [f64; 6],
}

impl Window {
    /// Σ t and Σ t² of t = 0..n−1.
    fn t_sums(&self) -> (f64, f64) {
        let n = self.n as f64;
        (n * (n - 1.0) / 2.0, (n - 1.0) * n * (2.0 * n - 1.0) / 6.0)
    }
}

impl SinusoidFit {
    /// A fit for a table turning `step_rad` per sample (|ω|/f_s), its scatter taken within
    /// windows of `window` samples (the static dwell; at least 2).
    pub fn new(step_rad: f64, window: u64) -> Self {
        Self {
            step_rad,
            window: window.max(2),
            n: 0,
            xx: Matrix3::zeros(),
            centre: [0.0; 6],
            xy: [Vector3::zeros(); 6],
            yy: [0.0; 6],
            windows: Vec::new(),
        }
    }

    /// Adds one sample of the six axes.
    pub fn push(&mut self, y: &[f64; 6]) {
        if self.n == 0 {
            self.centre = *y;
        }
        let (s, c) = (self.n as f64 * self.step_rad).sin_cos();
        let x = Vector3::new(1.0, c, s);
        self.xx += x * x.transpose();
        if self.n.is_multiple_of(self.window) {
            self.windows.push(Window {
                n: 0,
                x: Vector3::zeros(),
                tx: Vector3::zeros(),
                y: [0.0; 6],
                ty: [0.0; 6],
            });
        }
        let Some(w) = self.windows.last_mut() else {
            return; // unreachable: a window was pushed at n = 0
        };
        let t = w.n as f64;
        w.n += 1;
        w.x += x;
        w.tx += x * t;
        for (k, &yk) in y.iter().enumerate() {
            let d = yk - self.centre[k];
            self.xy[k] += x * d;
            self.yy[k] += d * d;
            w.y[k] += d;
            w.ty[k] += t * d;
        }
        self.n += 1;
    }

    /// Samples so far.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// Per axis: the residual variance after the fitted constant and sinusoid, about the
    /// residuals' straight line in each window, n − 2J − 2 degrees of freedom (a window of
    /// one sample has no slope and costs one; module docs). `None` with fewer than 2J + 3
    /// samples or when the regressors are degenerate (a table angle per sample of a
    /// multiple of π, or too little angle swept in all).
    pub fn residual_scatter(&self) -> Option<[Scatter; 6]> {
        let lines: u64 = self.windows.iter().map(|w| w.n.min(2)).sum();
        if self.n < lines + 3 {
            return None;
        }
        let inverse = self.xx.try_inverse()?;
        // A tiny pivot means the sinusoid cannot be told from the constant over the angle
        // swept: refuse rather than report a variance of rounding errors.
        let condition = self.xx.norm() * inverse.norm();
        if !(condition.is_finite() && condition < 1e8) {
            return None;
        }
        let dof = (self.n - lines - 2) as f64;
        Some(std::array::from_fn(|k| {
            let beta = inverse * self.xy[k];
            let rss = self.yy[k] - beta.dot(&self.xy[k]);
            // Σ_j [(Σ e)²/n_j + (Σ (t − t̄)·e)²/Σ (t − t̄)²] over the windows: the part of the
            // residuals that is their window lines.
            let between: f64 = self
                .windows
                .iter()
                .map(|w| {
                    let n = w.n as f64;
                    let sum = w.y[k] - w.x.dot(&beta);
                    let (st, stt) = w.t_sums();
                    let sxx = stt - st * st / n;
                    let line = if sxx > 0.0 {
                        let st_e = w.ty[k] - w.tx.dot(&beta) - st / n * sum;
                        st_e * st_e / sxx
                    } else {
                        0.0
                    };
                    sum * sum / n + line
                })
                .sum();
            Scatter {
                dof,
                variance: (rss - between).max(0.0) / dof,
            }
        }))
    }
}

/// The standard uncertainty a rate segment's mean rate gets from the assumption that it
/// spans whole revolutions, per block axis, rad/s (0 for a static segment).
///
/// The segment was `samples` samples at `sample_rate_hz`, meant as `turns` revolutions at
/// the commanded rate `table_rate_block_rad_per_s` (block frame; table axis vertical). The angle
/// really swept differs from 2π·turns by at most δθ = |n·|ω|/f_s − 2π·turns| (the rounding
/// to whole samples) + 2π·turns·ε (`rate_u_rel`, the table's relative rate uncertainty).
/// The horizontal Earth rate Ω_h = U·cos φ turning over the extra angle leaves a mean of at
/// most Ω_h·δθ/(2π·turns) (the integral of a unit vector turning by δθ is at most δθ long)
/// on the two axes across the table axis, taken as a uniform distribution (÷√3). Along the
/// table axis the rate itself is uncertain by ε·|ω| (a scale error of the reference),
/// taken as a standard uncertainty.
pub fn whole_turns_u_rad_per_s(
    table_rate_block_rad_per_s: &Vector3<f64>,
    site: &Site,
    samples: u64,
    sample_rate_hz: f64,
    turns: f64,
    rate_u_rel: f64,
) -> Vector3<f64> {
    let w = *table_rate_block_rad_per_s;
    let rate = w.norm();
    if rate == 0.0 || !(rate.is_finite() && turns > 0.0 && sample_rate_hz > 0.0) {
        return Vector3::zeros();
    }
    let tau = std::f64::consts::TAU;
    let swept = samples as f64 * rate / sample_rate_hz;
    let delta = (swept - tau * turns).abs() + tau * turns * rate_u_rel.abs();
    let horizontal = super::earth::EARTH_RATE_RAD_PER_S * site.latitude_deg.to_radians().cos();
    let across = horizontal * delta / (tau * turns) / 3f64.sqrt();
    let e = w / rate;
    Vector3::from_fn(|i, _| {
        let along = e[i].abs();
        (across * (1.0 - along * along).max(0.0).sqrt()).hypot(rate_u_rel.abs() * rate * along)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::prelude::*;
    use rand_distr::StandardNormal;

    #[test]
    fn the_sinusoid_at_the_table_rate_is_removed_and_only_the_noise_remains() {
        let step = 30f64.to_radians() / 1000.0;
        let n = (std::f64::consts::TAU / step).round() as usize;
        let mut rng = StdRng::seed_from_u64(7);
        let mut fit = SinusoidFit::new(step, 2000);
        let mut raw = RunningStats::new();
        let sigma = 2e-6;
        for k in 0..n {
            let phase = k as f64 * step + 0.7;
            let e: f64 = rng.sample(StandardNormal);
            let w = 0.52 + 5e-5 * phase.cos() + sigma * e;
            raw.push(w);
            fit.push(&[w; 6]);
        }
        let s = fit.residual_scatter().unwrap();
        assert_eq!(s[0].dof, (n - 2 * n.div_ceil(2000) - 2) as f64);
        let ratio = s[0].variance / (sigma * sigma);
        // χ²/dof with 12 000 degrees of freedom: within ±5 % at 4 σ.
        assert!((ratio - 1.0).abs() < 0.05, "{ratio}");
        assert!(Scatter::of(&raw).variance / (sigma * sigma) > 100.0);
    }

    #[test]
    fn the_whole_turn_assumption_costs_what_the_angle_can_be_off_by() {
        let site = Site {
            latitude_deg: 48.0,
            height_m: 0.0,
        };
        let w = Vector3::new(0.0, 0.0, 10f64.to_radians());
        // One exact turn in 36 000 samples: only the table's rate uncertainty is left.
        let u = whole_turns_u_rad_per_s(&w, &site, 36_000, 1000.0, 1.0, 1e-5);
        let horizontal = super::super::earth::EARTH_RATE_RAD_PER_S * 48f64.to_radians().cos();
        assert!((u.x - horizontal * 1e-5 / 3f64.sqrt()).abs() < 1e-20, "{u}");
        assert_eq!(u.x, u.y);
        assert!((u.z - 1e-5 * w.z).abs() < 1e-20);
        // Half a sample short: the rounding adds its angle.
        let short = whole_turns_u_rad_per_s(&w, &site, 35_999, 1000.0, 1.0, 0.0);
        let delta = w.z / 1000.0;
        let expect = horizontal * delta / std::f64::consts::TAU / 3f64.sqrt();
        assert!((short.x - expect).abs() < 1e-9 * expect, "{short}");
        assert_eq!(
            whole_turns_u_rad_per_s(&Vector3::zeros(), &site, 10, 1e3, 1.0, 1e-5),
            Vector3::zeros()
        );
    }

    #[test]
    fn a_drift_linear_within_the_windows_is_not_taken_for_motion() {
        // A scale factor drifting on a temperature ramp: the reading ramps by 20 σ over the
        // turn, ≈ 1.1 σ within each 2-s window; about the window means that alone would be
        // 1.10× the noise variance (1.1²/12), about the window lines it is the noise.
        let step = 10f64.to_radians() / 1000.0;
        let n = 36_000;
        let sigma = 1e-6;
        let ramp_per_sample = 20.0 * sigma / n as f64;
        let ratios: Vec<f64> = (0..20u64)
            .map(|seed| {
                let mut rng = StdRng::seed_from_u64(100 + seed);
                let mut fit = SinusoidFit::new(step, 2000);
                for k in 0..n {
                    let e: f64 = rng.sample(StandardNormal);
                    let w = 0.17 + 5e-5 * (k as f64 * step).cos() + ramp_per_sample * k as f64;
                    fit.push(&[w + sigma * e; 6]);
                }
                fit.residual_scatter().unwrap()[3].variance / (sigma * sigma)
            })
            .collect();
        // The mean of 20 ratios of χ²/35 962 per dof: σ ≈ 0.0017; within ±0.01 (6 σ). Each within
        // ±0.04 (5 σ of one).
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!((mean - 1.0).abs() < 0.01, "mean {mean}: {ratios:?}");
        assert!(ratios.iter().all(|r| (r - 1.0).abs() < 0.04), "{ratios:?}");
    }

    #[test]
    fn too_short_or_degenerate_fits_are_refused() {
        let mut fit = SinusoidFit::new(0.01, 100);
        for _ in 0..3 {
            fit.push(&[1.0; 6]);
        }
        assert!(fit.residual_scatter().is_none());
        let mut fit = SinusoidFit::new(std::f64::consts::PI, 100);
        for k in 0..100 {
            fit.push(&[k as f64; 6]);
        }
        assert!(fit.residual_scatter().is_none(), "sin kπ = 0 for every k");
    }

    #[test]
    fn a_slow_wander_is_not_taken_for_motion() {
        // A random walk of the bias over a 36 s turn adds to the scatter about the whole
        // segment's mean but hardly within 2 s windows.
        let step = 10f64.to_radians() / 1000.0;
        let n = 36_000;
        let sigma = 1e-6;
        let mut rng = StdRng::seed_from_u64(11);
        let mut fit = SinusoidFit::new(step, 2000);
        let mut whole = SinusoidFit::new(step, n as u64);
        let mut walk = 0.0;
        for k in 0..n {
            let e: f64 = rng.sample(StandardNormal);
            let r: f64 = rng.sample(StandardNormal);
            walk += 8e-9 * r;
            let w = 5e-5 * (k as f64 * step).sin() + walk + sigma * e;
            fit.push(&[w; 6]);
            whole.push(&[w; 6]);
        }
        let windowed = fit.residual_scatter().unwrap()[3].variance / (sigma * sigma);
        let long = whole.residual_scatter().unwrap()[3].variance / (sigma * sigma);
        assert!(
            windowed < 1.03 && long > 1.04,
            "windowed {windowed}, long {long}"
        );
    }
}
