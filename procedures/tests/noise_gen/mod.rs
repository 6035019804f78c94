//! Noise generators for the noise-analysis tests: white, random walk, quantization-like
//! white PM and true flicker (1/f) by Kasdin's method, all in the per-sample form the Allan
//! curve's IEEE 952 terms describe (N, K, Q, B of `procedures/src/allan/terms.rs`).

#![allow(dead_code)]

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

/// In-place iterative radix-2 FFT of (re, im); `inverse` without the 1/n.
fn fft(re: &mut [f64], im: &mut [f64], inverse: bool) {
    let n = re.len();
    assert!(n.is_power_of_two() && im.len() == n);
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let sign = if inverse { 1.0 } else { -1.0 };
    let mut len = 2;
    while len <= n {
        let ang = sign * std::f64::consts::TAU / len as f64;
        let (wr, wi) = (ang.cos(), ang.sin());
        for start in (0..n).step_by(len) {
            let (mut cr, mut ci) = (1.0, 0.0);
            for k in 0..len / 2 {
                let (a, b) = (start + k, start + k + len / 2);
                let tr = re[b] * cr - im[b] * ci;
                let ti = re[b] * ci + im[b] * cr;
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
                let next = cr * wr - ci * wi;
                ci = cr * wi + ci * wr;
                cr = next;
            }
        }
        len <<= 1;
    }
}

/// A seeded generator of the noise components at `rate_hz`.
pub struct Gen {
    rng: SmallRng,
    pub rate_hz: f64,
}

impl Gen {
    pub fn new(seed: u64, rate_hz: f64) -> Self {
        Self {
            rng: SmallRng::seed_from_u64(seed),
            rate_hz,
        }
    }

    fn normal(&mut self) -> f64 {
        self.rng.sample::<f64, _>(StandardNormal)
    }

    /// White rate noise of density `n_density` (u/√Hz): σ per sample N·√rate.
    pub fn white(&mut self, n: usize, n_density: f64) -> Vec<f64> {
        let sd = n_density * self.rate_hz.sqrt();
        (0..n).map(|_| sd * self.normal()).collect()
    }

    /// Rate random walk K (u/√s): steps of K·√τ₀.
    pub fn random_walk(&mut self, n: usize, k: f64) -> Vec<f64> {
        let step = k / self.rate_hz.sqrt();
        let mut walk = 0.0;
        (0..n)
            .map(|_| {
                walk += step * self.normal();
                walk
            })
            .collect()
    }

    /// White PM of the integrated signal with Q (u·s): y_i = (x_{i+1} − x_i)/τ₀, x white
    /// with σ = Q, so σ_A = √3·Q/τ.
    pub fn white_pm(&mut self, n: usize, q: f64) -> Vec<f64> {
        let x: Vec<f64> = (0..=n).map(|_| q * self.normal()).collect();
        x.windows(2).map(|w| (w[1] - w[0]) * self.rate_hz).collect()
    }

    /// Flicker rate noise of bias instability B (u), two-sided S(f) = B²/(2πf), by Kasdin &
    /// Walter (1992): white noise of σ = B filtered by h₀ = 1, h_k = h_{k−1}(k − ½)/k, whose
    /// spectrum is B²/|2 sin(πf/rate)| per sample, B²/(2πf) at low f. Allan floor 0.664·B.
    pub fn flicker(&mut self, n: usize, b: f64) -> Vec<f64> {
        let size = (2 * n).next_power_of_two();
        let mut hr = vec![0.0; size];
        let mut hi = vec![0.0; size];
        let mut h = 1.0;
        for (k, slot) in hr.iter_mut().take(n).enumerate() {
            if k > 0 {
                h *= (k as f64 - 0.5) / k as f64;
            }
            *slot = h;
        }
        let mut wr = vec![0.0; size];
        let mut wi = vec![0.0; size];
        for slot in wr.iter_mut().take(n) {
            *slot = b * self.normal();
        }
        fft(&mut hr, &mut hi, false);
        fft(&mut wr, &mut wi, false);
        for i in 0..size {
            let (a, c) = (hr[i] * wr[i] - hi[i] * wi[i], hr[i] * wi[i] + hi[i] * wr[i]);
            wr[i] = a;
            wi[i] = c;
        }
        fft(&mut wr, &mut wi, true);
        wr.truncate(n);
        wr.iter().map(|v| v / size as f64).collect()
    }
}

/// Element-wise sum of equally long series.
pub fn sum(parts: &[Vec<f64>]) -> Vec<f64> {
    let n = parts[0].len();
    (0..n).map(|i| parts.iter().map(|p| p[i]).sum()).collect()
}
