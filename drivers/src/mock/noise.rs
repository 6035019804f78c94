//! Extra noise processes of a simulated channel: bias instability (flicker-like), rate ramp
//! and a sinusoidal ripple, on top of the white noise and random walk of `analog.rs`.
//!
//! Bias instability: a flicker (1/f) floor is approximated by a sum of first-order
//! Gauss–Markov processes with correlation times τ_j one decade apart. A process of variance
//! s² and time constant τ has the two-sided spectrum 2s²τ/(1 + (2πfτ)²); summed one per
//! decade it is ≈ s²/(2f·ln 10). IEEE Std 952-1997 C.3's flicker spectrum B²/(2πf) is
//! two-sided, as every PSD of that annex (σ²(τ) = 4∫₀^∞ S(f)·sin⁴(πfτ)/(πfτ)² df), and gives
//! σ_A = √(2 ln 2/π)·B = 0.664·B on the floor; the two are equal when s = B·√(ln 10/π)
//! ≈ 0.856·B. Each is stepped exactly: x ← a·x + s·√(1 − a²)·w, a = e^(−dt/τ), w ~ N(0, 1),
//! starting from its stationary law.
//!
//! Nothing here draws a random number when the bias instability is 0, so blocks without it
//! keep their noise sequences.

use rand::prelude::*;
use rand_distr::StandardNormal;

use super::block::ChannelSpec;

/// The running state of one channel's extra noise.
#[derive(Debug, Clone)]
pub struct ExtraNoise {
    /// (τ_j s, s V, state V or None before the first sample).
    markov: Vec<(f64, f64, Option<f64>)>,
    ramp_v_per_s: f64,
    ripple_amplitude_v: f64,
    ripple_hz: f64,
}

impl ExtraNoise {
    /// The processes described by `ch` (none if all are 0).
    pub fn new(ch: &ChannelSpec) -> Self {
        let mut markov = Vec::new();
        if ch.bias_instability_v > 0.0 {
            let s = ch.bias_instability_v * (std::f64::consts::LN_10 / std::f64::consts::PI).sqrt();
            let mut tau = ch.bias_instability_tau_min_s;
            while tau <= ch.bias_instability_tau_max_s * (1.0 + 1e-9) && markov.len() < 16 {
                markov.push((tau, s, None));
                tau *= 10.0;
            }
        }
        Self {
            markov,
            ramp_v_per_s: ch.ramp_v_per_s,
            ripple_amplitude_v: ch.ripple_amplitude_v,
            ripple_hz: ch.ripple_hz,
        }
    }

    /// The extra offset at simulated time `time_s` (ramp) and ripple clock `ripple_time_s`,
    /// after a step of `dt_s`, V.
    pub fn sample(&mut self, rng: &mut StdRng, dt_s: f64, time_s: f64, ripple_time_s: f64) -> f64 {
        let mut v = 0.0;
        for (tau, s, state) in &mut self.markov {
            let w: f64 = rng.sample(StandardNormal);
            let x = match *state {
                None => *s * w,
                Some(x) => {
                    let a = (-dt_s / *tau).exp();
                    a * x + *s * (1.0 - a * a).sqrt() * w
                }
            };
            *state = Some(x);
            v += x;
        }
        if self.ramp_v_per_s != 0.0 {
            v += self.ramp_v_per_s * time_s;
        }
        if self.ripple_amplitude_v != 0.0 {
            v += self.ripple_amplitude_v
                * (std::f64::consts::TAU * self.ripple_hz * ripple_time_s).sin();
        }
        v
    }
}
