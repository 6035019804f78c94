//! Greenhall's equivalent degrees of freedom of the (overlapping) Allan and Hadamard
//! variances for a power-law noise of known type.
//!
//! C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances based on finite
//! differences", 35th PTTI (2003), and Greenhall, "Spectral ambiguity of Allan variance",
//! IEEE Trans. IM 47 (1998). The noise is S_y(f) ∝ f^α (α = 2 white PM, 1 flicker PM,
//! 0 white FM, −1 flicker FM, −2 random-walk FM, −3, −4), the statistic a d-th difference
//! (d = 2 Allan, 3 Hadamard) of the phase at averaging factor m, N phase points. With the
//! generalized autocovariance of the phase (eq. 7, `sw`), its sampled form (eq. 8, `sx`),
//! and the autocovariance of the d-th difference (eq. 9, `sz`), the EDF is
//!
//! ```text
//!     1/ν = BasicSum(J, M, S, F) / (M · sz(0)²)                                     (eq. 10, 13)
//!     BasicSum = sz(0)² + (1 − J/M)·sz(J/S)² + 2 Σ_{j=1}^{J−1} (1 − j/M)·sz(j/S)²
//! ```
//!
//! with F = m (unmodified variance), S = m (overlapping) or 1, L = 1 + m·d the filter
//! length, M = 1 + ⌊S(N − L)/m⌋ terms and J = min(M, (d+1)S). Past J = 100 the paper's
//! asymptotic forms take over (tables 2 and 3: 1/ν = (a₀ − a₁/r)/r, r = M/S). This is a
//! port of allantools 2024.6 `edf_greenhall` (unmodified, overlapping or not), checked
//! against it on the same arguments in `tests/station/noise_interop.rs`.

/// Longest exact sum before the asymptotic forms (the paper's J_max).
const J_MAX: f64 = 100.0;

/// Generalized autocovariance of the phase for S_y ∝ f^α (Greenhall eq. 7).
fn sw(t: f64, alpha: i32) -> f64 {
    let log_term = |p: i32| {
        if t == 0.0 {
            0.0
        } else {
            t.powi(p) * t.abs().ln()
        }
    };
    match alpha {
        2 => -t.abs(),
        1 => log_term(2),
        0 => t.abs().powi(3),
        -1 => log_term(4),
        -2 => t.abs().powi(5),
        -3 => log_term(6),
        _ => t.abs().powi(7),
    }
}

/// Its sampled form at filter factor `f` (eq. 8); `f = ∞` is the continuous limit.
fn sx(t: f64, f: f64, alpha: i32) -> f64 {
    if f.is_infinite() {
        return sw(t, alpha + 2);
    }
    f * f * (2.0 * sw(t, alpha) - sw(t - 1.0 / f, alpha) - sw(t + 1.0 / f, alpha))
}

/// Autocovariance of the d-th difference at lag t (in units of τ) (eq. 9).
fn sz(t: f64, f: f64, alpha: i32, d: u32) -> f64 {
    let weights: &[f64] = match d {
        1 => &[2.0, -1.0],
        2 => &[6.0, -4.0, 1.0],
        _ => &[20.0, -15.0, 6.0, -1.0],
    };
    weights
        .iter()
        .enumerate()
        .map(|(k, w)| {
            if k == 0 {
                w * sx(t, f, alpha)
            } else {
                let k = k as f64;
                w * (sx(t - k, f, alpha) + sx(t + k, f, alpha))
            }
        })
        .sum()
}

/// eq. 10.
fn basic_sum(j: f64, m: f64, s: f64, f: f64, alpha: i32, d: u32) -> f64 {
    let first = sz(0.0, f, alpha, d).powi(2);
    let second = (1.0 - j / m) * sz(j / s, f, alpha, d).powi(2);
    let third: f64 = (1..j as usize)
        .map(|i| {
            let i = i as f64;
            2.0 * (1.0 - i / m) * sz(i / s, f, alpha, d).powi(2)
        })
        .sum();
    first + second + third
}

/// Table 2 (a₀, a₁) for unmodified variances, or `None` where the paper has no entry.
fn table2(alpha: i32, d: u32) -> Option<(f64, f64)> {
    const T: [[(f64, f64); 3]; 7] = [
        [(1.5, 0.5), (35.0 / 18.0, 1.0), (231.0 / 100.0, 1.5)],
        [(78.6, 25.2), (790.0, 410.0), (9950.0, 6520.0)],
        [
            (2.0 / 3.0, 1.0 / 6.0),
            (2.0 / 3.0, 1.0 / 3.0),
            (7.0 / 9.0, 0.5),
        ],
        [(-1.0, -1.0), (0.852, 0.375), (0.997, 0.617)],
        [(-1.0, -1.0), (1.079, 0.368), (1.033, 0.607)],
        [(-1.0, -1.0), (-1.0, -1.0), (1.053, 0.553)],
        [(-1.0, -1.0), (-1.0, -1.0), (1.302, 0.535)],
    ];
    let row = usize::try_from(2 - alpha).ok()?;
    let entry = *T.get(row)?.get(usize::try_from(d).ok()?.checked_sub(1)?)?;
    (entry.0 > 0.0).then_some(entry)
}

/// Table 3 (b₀, b₁) for flicker PM (α = 1).
fn table3(d: u32) -> (f64, f64) {
    [(6.0, 4.0), (15.23, 12.0), (47.8, 40.0)][(d.clamp(1, 3) - 1) as usize]
}

/// Binomial coefficient C(n, k) for small n.
fn binomial(n: u32, k: u32) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * f64::from(n - i) / f64::from(i + 1))
}

/// Greenhall's EDF of the unmodified d-th-difference variance (d = 2 Allan, 3 Hadamard) at
/// averaging factor `m` from `n_phase` phase points (n samples of a rate-like signal are
/// n + 1 phase points), overlapping or not, for noise type `alpha`. `None` where the method
/// has no answer: α + 2d ≤ 1, α outside −4 … 2, fewer phase points than the filter needs,
/// or white PM with r = M/S ≤ d (allantools raises there too).
pub fn edf_greenhall(
    alpha: i32,
    d: u32,
    m: usize,
    n_phase: usize,
    overlapping: bool,
) -> Option<f64> {
    if !(1..=3).contains(&d) || !(-4..=2).contains(&alpha) || alpha + 2 * d as i32 <= 1 || m == 0 {
        return None;
    }
    let mf = m as f64;
    let f = mf;
    let s = if overlapping { mf } else { 1.0 };
    let df = f64::from(d);
    let l = mf / f + mf * df;
    let n = n_phase as f64;
    if n < l {
        return None;
    }
    let big_m = 1.0 + (s * (n - l) / mf).floor();
    let j = big_m.min((df + 1.0) * s);
    let r = big_m / s;
    let inv = match alpha {
        a if a <= 0 => {
            if j <= J_MAX {
                let mp = if mf * (df + 1.0) <= J_MAX {
                    mf
                } else {
                    f64::INFINITY
                };
                basic_sum(j, big_m, s, mp, a, d) / (sz(0.0, mp, a, d).powi(2) * big_m)
            } else if r > df + 1.0 {
                let (a0, a1) = table2(a, d)?;
                (a0 - a1 / r) / r
            } else {
                let mp = J_MAX / r;
                basic_sum(J_MAX, J_MAX, mp, f64::INFINITY, a, d)
                    / (sz(0.0, f64::INFINITY, a, d).powi(2) * J_MAX)
            }
        }
        1 => {
            let (b0, b1) = table3(d);
            if j <= J_MAX {
                basic_sum(j, big_m, s, mf, 1, d) / (sz(0.0, mf, 1, d).powi(2) * big_m)
            } else if r > df + 1.0 {
                let (a0, a1) = table2(1, d)?;
                (a0 - a1 / r) / ((b0 + b1 * mf.ln()).powi(2) * r)
            } else {
                let mp = J_MAX / r;
                basic_sum(J_MAX, J_MAX, mp, mp, 1, d) / ((b0 + b1 * mf.ln()).powi(2) * J_MAX)
            }
        }
        _ => {
            if r.ceil() <= df {
                return None;
            }
            let a0 = binomial(4 * d, 2 * d) / binomial(2 * d, d).powi(2);
            let a1 = df / 2.0;
            (a0 - a1 / r) / big_m
        }
    };
    let nu = 1.0 / inv;
    (nu.is_finite() && nu > 0.0).then_some(nu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn white_fm_overlapping_allan_approaches_the_asymptote() {
        // Table 2, α = 0, d = 2: 1/ν = (2/3 − (1/3)/r)/r with r = M/m.
        let (n, m) = (1_000_001, 1000);
        let nu = edf_greenhall(0, 2, m, n, true).unwrap();
        let big_m = 1.0 + ((n - 1 - 2 * m) as f64 * m as f64 / m as f64).floor();
        let r = big_m / m as f64;
        assert!((nu - r / (2.0 / 3.0 - 1.0 / 3.0 / r)).abs() < 1e-9 * nu);
        // Non-overlapping: fewer degrees of freedom.
        assert!(edf_greenhall(0, 2, m, n, false).unwrap() < nu);
    }

    #[test]
    fn refuses_what_the_method_does_not_cover() {
        assert_eq!(edf_greenhall(-3, 2, 4, 1000, true), None);
        assert_eq!(edf_greenhall(0, 2, 600, 1000, true), None);
        assert_eq!(edf_greenhall(0, 4, 4, 1000, true), None);
        assert!(edf_greenhall(-4, 3, 4, 1000, true).is_some());
    }
}
