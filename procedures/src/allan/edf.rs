//! Equivalent degrees of freedom of the overlapping estimators and chi-squared confidence
//! intervals for them.
//!
//! An estimate σ̂² of a variance with ν equivalent degrees of freedom is distributed as
//! σ²·χ²(ν)/ν (NIST SP 1065 §5.3), so the interval at confidence c is
//!
//! ```text
//!     σ̂·√(ν/χ²_{(1+c)/2}(ν))  ≤  σ  ≤  σ̂·√(ν/χ²_{(1−c)/2}(ν))                  (SP 1065 eq. 34)
//! ```
//!
//! ν at each point is Greenhall's ([`super::greenhall`]) for the noise type identified at
//! that τ ([`super::noise_id`]), as SP 1065 §5.3 and Stable32 do: the overlapping Allan
//! variance is the d = 2 difference of N = n + 1 phase points, the Hadamard d = 3. Where
//! Greenhall's method has no answer (white PM at the last τ, r ≤ d), the smallest of the
//! simple empirical fits of Howe, Allan & Barnes (1981), as tabulated in SP 1065 §5.3, is
//! used, which is conservative:
//!
//! ```text
//!     white FM:   ν = [3(N−1)/(2m) − 2(N−2)/N] · 4m²/(4m²+5)
//!     flicker FM: ν = 2(N−2)²/(2.3N−4.9)  (m = 1),   5N²/(4m(N+3m))  (m ≥ 2)
//!     RW FM:      ν = (N−2)/m · [(N−1)² − 3m(N−1) + 4m²]/(N−3)²
//! ```
//!
//! (for the Hadamard variance evaluated with N reduced by m, the same number of terms
//! n − 3m + 1 as the Allan estimator; an approximation, not a published fit), kept within
//! [1, number of terms].
//!
//! The chi-squared quantiles are computed exactly (bisection on the regularised incomplete
//! gamma function), since ν is small at the longest τ where the Wilson–Hilferty
//! approximation of [`crate::stats::chi_squared_quantile`] is poor in the tails.

use super::deviation::DeviationKind;

/// ν of the overlapping `kind` variance at averaging factor `m` from `n` samples for noise
/// type `alpha` (S_y ∝ f^α): Greenhall's, or [`equivalent_dof`] where his method has none.
pub fn point_edf(kind: DeviationKind, alpha: i32, n: usize, m: usize) -> f64 {
    super::greenhall::edf_greenhall(alpha, kind.span() as u32, m, n + 1, true)
        .unwrap_or_else(|| equivalent_dof(kind, n, m))
}

/// The conservative ν of the overlapping `kind` variance at averaging factor `m` from `n`
/// samples whatever the noise (the smallest of the simple fits of the module doc).
pub fn equivalent_dof(kind: DeviationKind, n: usize, m: usize) -> f64 {
    let span = kind.span();
    if m == 0 || m.saturating_mul(span) > n {
        return 0.0;
    }
    let terms = (n - span * m + 1) as f64;
    // Phase points N = n + 1; the Hadamard variance uses N − m (same number of terms).
    let np = match kind {
        DeviationKind::Allan => (n + 1) as f64,
        DeviationKind::Hadamard => (n + 1 - m) as f64,
    };
    let mf = m as f64;
    let white = (3.0 * (np - 1.0) / (2.0 * mf) - 2.0 * (np - 2.0) / np) * 4.0 * mf * mf
        / (4.0 * mf * mf + 5.0);
    let flicker = if m == 1 {
        2.0 * (np - 2.0).powi(2) / (2.3 * np - 4.9)
    } else {
        5.0 * np * np / (4.0 * mf * (np + 3.0 * mf))
    };
    let rw = (np - 2.0) / mf * ((np - 1.0).powi(2) - 3.0 * mf * (np - 1.0) + 4.0 * mf * mf)
        / (np - 3.0).powi(2);
    let nu = [white, flicker, rw]
        .into_iter()
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold(f64::INFINITY, f64::min);
    if nu.is_finite() {
        nu.clamp(1.0, terms.max(1.0))
    } else {
        1.0
    }
}

/// The interval [low, high] for a deviation `dev` with `dof` equivalent degrees of freedom at
/// confidence `confidence` ∈ (0, 1) (SP 1065 eq. 34). NaNs if the arguments are unusable.
pub fn confidence_interval(dev: f64, dof: f64, confidence: f64) -> (f64, f64) {
    let lo_q = chi_squared_quantile_exact(0.5 * (1.0 + confidence), dof);
    let hi_q = chi_squared_quantile_exact(0.5 * (1.0 - confidence), dof);
    (dev * (dof / lo_q).sqrt(), dev * (dof / hi_q).sqrt())
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error ≈ 10⁻¹⁵).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1−x) = π/sin(πx).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised lower incomplete gamma P(a, x): series below a + 1, continued fraction
/// (modified Lentz) above (Numerical Recipes §6.2).
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_pre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..1000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum.ln() + ln_pre).exp().min(1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - (h.ln() + ln_pre).exp()).max(0.0)
    }
}

/// Cumulative distribution of χ²(ν) at x: P(ν/2, x/2).
pub fn chi_squared_cdf(x: f64, dof: f64) -> f64 {
    if !(dof > 0.0 && dof.is_finite()) || x.is_nan() {
        return f64::NAN;
    }
    gamma_p(0.5 * dof, 0.5 * x)
}

/// Quantile χ²_p(ν), the inverse of [`chi_squared_cdf`], by bisection to 10⁻¹² relative.
/// NaN if p ∉ (0, 1) or ν is not finite and positive.
///
/// ```
/// use strapcal_procedures::allan::chi_squared_quantile_exact;
/// assert!((chi_squared_quantile_exact(0.025, 3.0) - 0.215_795).abs() < 1e-5);
/// ```
pub fn chi_squared_quantile_exact(p: f64, dof: f64) -> f64 {
    if !(p > 0.0 && p < 1.0 && dof > 0.0 && dof.is_finite()) {
        return f64::NAN;
    }
    let mut hi = dof.max(1.0);
    while chi_squared_cdf(hi, dof) < p {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi_squared_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_squared_quantiles_match_tables() {
        // (p, ν, tabulated)
        for (p, dof, expected) in [
            (0.025, 1.0, 0.000_982_069),
            (0.975, 1.0, 5.023_886),
            (0.025, 2.0, 0.050_635_6),
            (0.975, 3.0, 9.348_404),
            (0.05, 10.0, 3.940_299),
            (0.95, 30.0, 43.772_97),
            (0.5, 3.0, 2.365_974),
            (0.5, 1.0, 0.454_936),
        ] {
            let got = chi_squared_quantile_exact(p, dof);
            assert!(
                ((got - expected) / expected).abs() < 1e-5,
                "χ²_{p}({dof}) = {got}, table {expected}"
            );
        }
        assert!(chi_squared_quantile_exact(0.0, 3.0).is_nan());
        assert!(chi_squared_quantile_exact(0.5, 0.0).is_nan());
    }

    #[test]
    fn interval_brackets_estimate_and_narrows_with_dof() {
        let (lo, hi) = confidence_interval(1.0, 10.0, 0.95);
        assert!(lo < 1.0 && hi > 1.0);
        let (lo2, hi2) = confidence_interval(1.0, 1000.0, 0.95);
        assert!(lo2 > lo && hi2 < hi);
        assert!((hi2 - lo2) < 0.1);
    }

    #[test]
    fn dof_is_within_terms_and_falls_with_m() {
        let n = 10_000;
        let mut last = f64::INFINITY;
        for m in [1, 2, 4, 64, 1024, 4096] {
            let nu = equivalent_dof(DeviationKind::Allan, n, m);
            assert!(nu >= 1.0 && nu <= (n - 2 * m + 1) as f64, "m {m}: {nu}");
            assert!(nu < last);
            last = nu;
        }
        assert_eq!(equivalent_dof(DeviationKind::Allan, n, 5001), 0.0);
        assert!(equivalent_dof(DeviationKind::Hadamard, n, 3333) >= 1.0);
    }
}
