//! The covariance of the overlapping Allan variances of one recording at its octave τ,
//! under a fitted IEEE 952 model: what the term fit weights by and the goodness-of-fit test
//! measures against.
//!
//! The model's rate-like noise has the one-sided spectrum (SP 1065 Table 2, IEEE 952 C.1–C.4)
//!
//! ```text
//!     S_y(f) = h₂f² + h₀ + h₋₁/f + h₋₂/f²,   h₂ = 4π²C₋₂/(3f_h), h₀ = 2C₋₁,
//!                                            h₋₁ = C₀/(2 ln 2),  h₋₂ = 3C₁/(2π²)
//! ```
//!
//! (f_h = rate/2; the rate ramp C₂ is deterministic and adds no variance). The Allan
//! estimator at τ = mτ₀ is the mean over T terms of u_j², u_j = (ȳ_{j+m} − ȳ_j)/√2, a filter
//! of the samples with |H_m(f)|² = 2 sin⁴(πfτ)/(m² sin²(πfτ₀)). For a Gaussian stationary
//! u, Var(mean of u²) = (2/T)·Σ_l R_u(l)² and, by Parseval,
//!
//! ```text
//!     Cov(σ̂²_i, σ̂²_j) ≈ rate · I_ij / max(T_i, T_j),   I_ij = ∫₀^{f_h} S_y² |H_i|² |H_j|² df
//! ```
//!
//! (the count of term pairs at each lag taken as min(T_i, T_j)). That is exact for long
//! records and short τ; at the longest τ, where T is a few m, it is not, so the variances are
//! taken from Greenhall's EDF for the model's dominant noise type there, scaled by the ratio
//! of the mixture's spectral EDF to that type's alone (the finite-record correction of a
//! pure type carried to the mixture), and only the correlations ρ_ij = Cov/√(Var_i Var_j)
//! from the integrals. The integrals run on a logarithmic grid (128 points per octave) from
//! 1/(1024 τ_max) to f_h; above fτ = 16 each sin⁴(πfτ) is replaced by its mean 3/8, and a
//! product of two such by its mean (35/128 for equal τ, 7/64 for τ and 2τ, 9/64 beyond).

use super::greenhall::edf_greenhall;

/// One octave point as the covariance needs it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Level {
    /// Averaging factor m.
    pub m: usize,
    /// Number of terms T.
    pub terms: usize,
}

/// The model's spectrum and the octave filters on one frequency grid.
struct Spectral<'a> {
    levels: &'a [Level],
    rate_hz: f64,
    /// (h, exponent of f) per component: white PM, white FM, flicker FM, RW FM.
    h: [(f64, i32); 4],
    grid: Vec<f64>,
    /// Quadrature weights on the grid.
    weight: Vec<f64>,
    /// |H_i|² per level on the grid, and whether its sin⁴ was replaced by the mean 3/8.
    transfer: Vec<Vec<(f64, bool)>>,
    /// S_y on the grid: all components, then each alone.
    spectra: [Vec<f64>; 5],
}

impl<'a> Spectral<'a> {
    fn new(levels: &'a [Level], rate_hz: f64, c: &[f64; 5]) -> Option<Self> {
        let tau0 = 1.0 / rate_hz;
        let f_h = rate_hz / 2.0;
        let pi = std::f64::consts::PI;
        let h = [
            (4.0 * pi * pi * c[0] / (3.0 * f_h), 2),
            (2.0 * c[1], 0),
            (c[2] / (2.0 * std::f64::consts::LN_2), -1),
            (3.0 * c[3] / (2.0 * pi * pi), -2),
        ];
        if !h.iter().any(|(hk, _)| *hk > 0.0) || levels.is_empty() {
            return None;
        }
        let tau_max = levels.iter().map(|l| l.m).max().unwrap_or(1) as f64 * tau0;
        let f_min = 1.0 / (1024.0 * tau_max);
        let steps = ((f_h / f_min).log2() * 128.0).ceil().max(16.0) as usize;
        let grid: Vec<f64> = (0..=steps)
            .map(|g| f_min * (f_h / f_min).powf(g as f64 / steps as f64))
            .collect();
        // Trapezoid weights, plus the rectangle [0, f_min] on the first point.
        let mut weight = vec![0.0; grid.len()];
        for g in 0..grid.len() - 1 {
            let df = grid[g + 1] - grid[g];
            weight[g] += 0.5 * df;
            weight[g + 1] += 0.5 * df;
        }
        weight[0] += f_min;
        let transfer = levels
            .iter()
            .map(|l| {
                let mf = l.m as f64;
                let tau = mf * tau0;
                grid.iter()
                    .map(|&f| {
                        let den = mf * mf * (pi * f * tau0).sin().powi(2);
                        if f * tau > 16.0 {
                            (2.0 * 0.375 / den, true)
                        } else {
                            (2.0 * (pi * f * tau).sin().powi(4) / den, false)
                        }
                    })
                    .collect()
            })
            .collect();
        let mut sp = Self {
            levels,
            rate_hz,
            h,
            grid,
            weight,
            transfer,
            spectra: Default::default(),
        };
        sp.spectra = std::array::from_fn(|q| {
            let only = q.checked_sub(1);
            sp.grid.iter().map(|&f| sp.spectrum(f, only)).collect()
        });
        Some(sp)
    }

    /// S_y on the grid, of component `only` or of all.
    fn on_grid(&self, only: Option<usize>) -> &[f64] {
        &self.spectra[only.map_or(0, |o| o + 1)]
    }

    /// S_y(f), of component `only` or of all.
    /// White PM is taken in its sampled form h₂·sin²(πfτ₀)/(πτ₀)² (the differences of a
    /// white phase), which is where its Allan variance 3h₂f_h/(4π²τ²) holds exactly.
    fn spectrum(&self, f: f64, only: Option<usize>) -> f64 {
        let tau0 = 1.0 / self.rate_hz;
        self.h
            .iter()
            .enumerate()
            .filter(|(k, _)| only.is_none_or(|o| o == *k))
            .map(|(k, (hk, e))| {
                let shape = if k == 0 {
                    (std::f64::consts::PI * f * tau0).sin().powi(2)
                        / (std::f64::consts::PI * tau0).powi(2)
                } else {
                    f.powi(*e)
                };
                hk.max(0.0) * shape
            })
            .sum()
    }

    /// The Allan variance at level i: ∫ S_y |H_i|² df.
    fn avar(&self, i: usize, only: Option<usize>) -> f64 {
        let s = self.on_grid(only);
        (0..self.grid.len())
            .map(|g| self.weight[g] * s[g] * self.transfer[i][g].0)
            .sum()
    }

    /// I_ij = ∫ S_y² |H_i|² |H_j|² df.
    fn integral(&self, i: usize, j: usize, only: Option<usize>) -> f64 {
        let ratio = (self.levels[i].m.max(self.levels[j].m)
            / self.levels[i].m.min(self.levels[j].m).max(1))
        .trailing_zeros();
        // Mean of sin⁴(x)·sin⁴(2^r x) over (3/8)².
        let both = match ratio {
            0 => 35.0 / 18.0,
            1 => 7.0 / 9.0,
            _ => 1.0,
        };
        let s = self.on_grid(only);
        let (ti, tj) = (&self.transfer[i], &self.transfer[j]);
        (0..self.grid.len())
            .map(|g| {
                let ((hi, oi), (hj, oj)) = (ti[g], tj[g]);
                self.weight[g] * s[g] * s[g] * hi * hj * if oi && oj { both } else { 1.0 }
            })
            .sum()
    }

    /// The EDF of the variance at level i for a long record: 2·AVAR²·T/(rate·I_ii).
    fn edf(&self, i: usize, only: Option<usize>) -> f64 {
        let a = self.avar(i, only);
        2.0 * a * a * self.levels[i].terms as f64 / (self.rate_hz * self.integral(i, i, only))
    }
}

/// The model's variances' degrees of freedom ν_i and correlation matrix ρ (row-major, k×k)
/// at `levels` of a recording of `n` samples at `rate_hz`, for model coefficients `c`
/// (σ² = Σ C_k τ^k, k = −2 … 2). `None` if the model has no noise component.
pub(crate) fn model_covariance(
    levels: &[Level],
    n: usize,
    rate_hz: f64,
    c: &[f64; 5],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let sp = Spectral::new(levels, rate_hz, c)?;
    let k = levels.len();
    let diag: Vec<f64> = (0..k).map(|i| sp.integral(i, i, None)).collect();
    let mut rho = vec![0.0; k * k];
    for i in 0..k {
        rho[i * k + i] = 1.0;
        for j in i + 1..k {
            let (ti, tj) = (levels[i].terms as f64, levels[j].terms as f64);
            let r = (ti.min(tj) / ti.max(tj)).sqrt() * sp.integral(i, j, None)
                / (diag[i] * diag[j]).sqrt();
            let r = if r.is_finite() {
                r.clamp(-0.999, 0.999)
            } else {
                0.0
            };
            rho[i * k + j] = r;
            rho[j * k + i] = r;
        }
    }
    let alpha_of = [2, 0, -1, -2];
    let tau0 = 1.0 / rate_hz;
    let nu = (0..k)
        .map(|i| {
            let l = levels[i];
            let tau = l.m as f64 * tau0;
            // The dominant noise component at τ_i (largest C_k τ^k).
            let dominant = (0..4)
                .filter(|&q| c[q] > 0.0)
                .max_by(|&a, &b| {
                    let va = c[a] * tau.powi(a as i32 - 2);
                    let vb = c[b] * tau.powi(b as i32 - 2);
                    va.total_cmp(&vb)
                })
                .unwrap_or(1);
            let correction = edf_greenhall(alpha_of[dominant], 2, l.m, n + 1, true)
                .map(|g| g / sp.edf(i, Some(dominant)))
                .filter(|r| r.is_finite() && *r > 0.0)
                .unwrap_or(1.0);
            let nu = sp.edf(i, None) * correction;
            if nu.is_finite() && nu > 0.0 { nu } else { 1.0 }
        })
        .collect();
    Some((nu, rho))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn levels(n: usize) -> Vec<Level> {
        std::iter::successors(Some(1usize), |m| Some(m * 2))
            .take_while(|m| 2 * m <= n)
            .map(|m| Level {
                m,
                terms: n - 2 * m + 1,
            })
            .collect()
    }

    #[test]
    fn the_spectral_variances_match_the_model_and_greenhall() {
        let n = 1 << 20;
        let lv = levels(n);
        let rate = 100.0;
        for (k, alpha) in [(0usize, 2), (1, 0), (2, -1), (3, -2)] {
            let mut c = [0.0; 5];
            c[k] = 1e-12;
            let sp = Spectral::new(&lv, rate, &c).unwrap();
            for (i, l) in lv
                .iter()
                .enumerate()
                .filter(|(_, l)| l.m >= 4 && 64 * l.m <= n)
            {
                let tau = l.m as f64 / rate;
                let model = c[k] * tau.powi(k as i32 - 2);
                let avar = sp.avar(i, None);
                // The discrete filters give the continuous-time values at m ≥ 4 to a few %.
                let tol = 0.03;
                assert!(
                    ((avar - model) / model).abs() < tol,
                    "α {alpha} m {}: {avar} vs {model}",
                    l.m
                );
                let nu = sp.edf(i, None);
                if l.m >= 64 {
                    // Greenhall's discrete-time forms differ from sampled data at short τ.
                    let g = edf_greenhall(alpha, 2, l.m, n + 1, true).unwrap();
                    assert!(
                        ((nu - g) / g).abs() < 0.1,
                        "α {alpha} m {}: spectral ν {nu} vs Greenhall {g}",
                        l.m
                    );
                }
                if k == 1 {
                    // White FM on sampled data: the Howe–Allan–Barnes form (SP 1065 §5.3).
                    let (np, mf) = ((n + 1) as f64, l.m as f64);
                    let hab =
                        (3.0 * (np - 1.0) / (2.0 * mf) - 2.0 * (np - 2.0) / np) * 4.0 * mf * mf
                            / (4.0 * mf * mf + 5.0);
                    assert!(
                        ((nu - hab) / hab).abs() < 0.02,
                        "m {}: spectral ν {nu} vs HAB {hab}",
                        l.m
                    );
                }
            }
        }
    }

    #[test]
    fn pure_types_reproduce_greenhall_and_correlations_fall_with_distance() {
        let n = 1 << 20;
        let lv = levels(n);
        for (k, alpha) in [(1usize, 0), (2, -1), (3, -2)] {
            let mut c = [0.0; 5];
            c[k] = 1e-12;
            let (nu, rho) = model_covariance(&lv, n, 100.0, &c).unwrap();
            for (i, l) in lv.iter().enumerate() {
                let g = edf_greenhall(alpha, 2, l.m, n + 1, true).unwrap();
                assert!(
                    ((nu[i] - g) / g).abs() < 1e-6,
                    "α {alpha} m {}: {} vs {g}",
                    l.m,
                    nu[i]
                );
            }
            let kk = lv.len();
            // Neighbours correlate, far octaves much less.
            let near = rho[5 * kk + 6];
            let far = rho[5 * kk + 12];
            assert!(near > 0.2 && near < 0.95, "α {alpha}: ρ(32, 64) = {near}");
            assert!(far < near, "α {alpha}: ρ(32, 4096) = {far} ≥ {near}");
        }
    }
}
