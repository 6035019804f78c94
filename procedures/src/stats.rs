//! Basic statistics: streaming mean/variance, the median and χ² quantiles.
//!
//! These are the building blocks of the Type A evaluations (GUM 4.2) used by the cycle
//! accumulator and by the stage combination. Everything here is allocation-free.

use serde::{Deserialize, Serialize};

/// Streaming mean and variance (Welford's algorithm; Chan et al. for merging).
///
/// Numerically stable for data with a large common offset (e.g. 10 V readings with µV noise),
/// unlike the naive Σx² − (Σx)²/n.
///
/// ```
/// use strapcal_procedures::RunningStats;
/// let mut s = RunningStats::new();
/// for x in [1.0, 2.0, 3.0, 4.0] {
///     s.push(x);
/// }
/// assert_eq!(s.mean(), 2.5);
/// assert!((s.variance() - 5.0 / 3.0).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunningStats {
    count: u64,
    mean: f64,
    /// Σ (xᵢ − x̄)², the sum of squared deviations.
    m2: f64,
}

impl RunningStats {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds an accumulator from `count` values with mean `mean` and sum of squared
    /// deviations `m2`.
    pub(crate) fn from_parts(count: u64, mean: f64, m2: f64) -> Self {
        Self { count, mean, m2 }
    }

    /// Adds one value (Welford: δ = x − x̄ₙ₋₁, x̄ₙ = x̄ₙ₋₁ + δ/n, M2ₙ = M2ₙ₋₁ + δ·(x − x̄ₙ)).
    pub fn push(&mut self, x: f64) {
        self.count += 1;
        let delta = x - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// Adds all values seen by `other` (Chan et al. pairwise update:
    /// M2 = M2_a + M2_b + δ²·n_a·n_b/n, δ = x̄_b − x̄_a).
    pub fn merge(&mut self, other: &RunningStats) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = *other;
            return;
        }
        let n_a = self.count as f64;
        let n_b = other.count as f64;
        let n = n_a + n_b;
        let delta = other.mean - self.mean;
        self.mean += delta * n_b / n;
        self.m2 += other.m2 + delta * delta * n_a * n_b / n;
        self.count += other.count;
    }

    /// Number of values pushed.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Arithmetic mean (GUM 4.2.1, eq. 3); 0 when empty.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Sample variance s² = Σ(xᵢ − x̄)²/(n − 1) (GUM 4.2.2, eq. 4); 0 when n < 2.
    pub fn variance(&self) -> f64 {
        if self.count < 2 {
            0.0
        } else {
            self.m2 / (self.count - 1) as f64
        }
    }

    /// Sample standard deviation s (see [`variance`](Self::variance)).
    pub fn std_dev(&self) -> f64 {
        self.variance().sqrt()
    }

    /// Experimental standard deviation of the mean s/√n (GUM 4.2.3, eq. 5); 0 when empty.
    pub fn std_error(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.std_dev() / (self.count as f64).sqrt()
        }
    }
}

/// Median of `xs` (reorders the slice). `None` if it is empty or holds a NaN.
///
/// For an even count it is the mean of the two middle values.
pub fn median(xs: &mut [f64]) -> Option<f64> {
    if xs.is_empty() || xs.iter().any(|x| x.is_nan()) {
        return None;
    }
    xs.sort_unstable_by(f64::total_cmp);
    let n = xs.len();
    Some(if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    })
}

/// Quantile function of the standard normal distribution, Φ⁻¹(p).
///
/// Acklam's rational approximation, relative error below 1.2·10⁻⁹ over (0, 1).
/// Returns NaN outside (0, 1).
pub fn normal_quantile(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Quantile χ²_p(ν) of the chi-squared distribution with `dof` = ν degrees of freedom.
///
/// * ν = 1: exact, χ² = z²₍₁₊ₚ₎/₂ (the square of a standard normal).
/// * ν = 2: exact, χ² = −2·ln(1 − p) (an exponential with mean 2).
/// * otherwise: Wilson–Hilferty, χ² ≈ ν·(1 − 2/(9ν) + z_p·√(2/(9ν)))³.
///   For p = 0.95 its relative error is about −0.5 % at ν = 3, −0.3 % at ν = 4, −0.1 % at
///   ν = 10 and below 0.05 % from ν = 30 (compare the tabulated 7.815, 9.488, 18.307, 43.773).
///   It is worse in the far tails at small ν; it is meant for consistency tests at p ≈ 0.9–0.99.
///
/// Returns NaN if p ∉ (0, 1) or ν is not finite and positive.
///
/// ```
/// use strapcal_procedures::chi_squared_quantile;
/// assert!((chi_squared_quantile(0.95, 4.0) - 9.488).abs() < 0.05);
/// ```
pub fn chi_squared_quantile(p: f64, dof: f64) -> f64 {
    if !(p > 0.0 && p < 1.0 && dof > 0.0 && dof.is_finite()) {
        return f64::NAN;
    }
    if dof == 1.0 {
        let z = normal_quantile(0.5 * (1.0 + p));
        return z * z;
    }
    if dof == 2.0 {
        return -2.0 * (-p).ln_1p();
    }
    let z = normal_quantile(p);
    let a = 2.0 / (9.0 * dof);
    let c = 1.0 - a + z * a.sqrt();
    // For tiny ν and small p the cube root term can go negative; the quantile is then ≈ 0.
    dof * c.max(0.0).powi(3)
}

/// Quantile of Fisher's F distribution with (d₁, d₂) degrees of freedom (the ratio of two
/// independent variance estimates), by Paulson's (1942) normal approximation of the cube
/// root of F, the Wilson–Hilferty transform applied to both:
///
/// ```text
///     z = ((1 − 2/(9d₂))·u − (1 − 2/(9d₁))) / √(2/(9d₁) + 2/(9d₂)·u²),   u = F^(1/3)
/// ```
///
/// solved for u at z = Φ⁻¹(p). Within ≈ 1 % of the exact value for d₁, d₂ ≥ 5 at
/// p ≤ 0.99 and better at the large degrees of freedom of a motion test. `d₂ = ∞` (the
/// denominator variance known exactly) gives χ²(p, d₁)/d₁. NaN for p ∉ (0, 1) or bad dof.
///
/// ```
/// use strapcal_procedures::stats::f_quantile;
/// assert!((f_quantile(0.95, 10.0, 20.0) - 2.348).abs() < 0.03);
/// ```
pub fn f_quantile(p: f64, d1: f64, d2: f64) -> f64 {
    if !(p > 0.0 && p < 1.0 && d1 > 0.0 && d1.is_finite() && d2 > 0.0) {
        return f64::NAN;
    }
    if d2.is_infinite() {
        return chi_squared_quantile(p, d1) / d1;
    }
    let z = normal_quantile(p);
    let (c1, c2) = (2.0 / (9.0 * d1), 2.0 / (9.0 * d2));
    let (a, b) = (1.0 - c2, 1.0 - c1);
    // (a·u − b)² = z²·(c1 + c2·u²): a quadratic in u, the larger root for p > ½.
    let qa = a * a - z * z * c2;
    let qb = -2.0 * a * b;
    let qc = b * b - z * z * c1;
    let disc = qb * qb - 4.0 * qa * qc;
    if !(qa > 0.0 && disc >= 0.0) {
        return f64::NAN;
    }
    let root = if z >= 0.0 {
        (-qb + disc.sqrt()) / (2.0 * qa)
    } else {
        (-qb - disc.sqrt()) / (2.0 * qa)
    };
    root.max(0.0).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f_quantiles_match_the_tables() {
        // Exact values (R: qf(p, d1, d2)).
        for (p, d1, d2, exact) in [
            (0.95, 10.0, 20.0, 2.347_878),
            (0.99, 5.0, 10.0, 5.636_326),
            (0.95, 100.0, 100.0, 1.392_464),
        ] {
            let got = f_quantile(p, d1, d2);
            assert!(
                (got / exact - 1.0).abs() < 0.01,
                "F({p}; {d1}, {d2}) = {got}, exact {exact}"
            );
        }
        let chi = chi_squared_quantile(0.99, 50.0) / 50.0;
        assert_eq!(f_quantile(0.99, 50.0, f64::INFINITY), chi);
        assert!((f_quantile(0.99, 50.0, 1e12) / chi - 1.0).abs() < 1e-6);
        assert!(f_quantile(1.0, 5.0, 5.0).is_nan());
    }

    #[test]
    fn running_stats_small_example() {
        let mut s = RunningStats::new();
        assert_eq!(s.count(), 0);
        assert_eq!(s.variance(), 0.0);
        assert_eq!(s.std_error(), 0.0);
        s.push(2.0);
        assert_eq!(s.variance(), 0.0, "one value has no spread");
        for x in [4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0] {
            s.push(x);
        }
        // Classic example: mean 5, Σ(x−x̄)² = 32.
        assert_eq!(s.count(), 8);
        assert!((s.mean() - 5.0).abs() < 1e-15);
        assert!((s.variance() - 32.0 / 7.0).abs() < 1e-12);
        assert!((s.std_error() - (32.0f64 / 7.0).sqrt() / 8f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn running_stats_is_stable_with_large_offset() {
        let mut s = RunningStats::new();
        for i in 0..1000 {
            s.push(10.0 + if i % 2 == 0 { 1e-6 } else { -1e-6 });
        }
        let sd_expected = 1e-6 * (1000.0f64 / 999.0).sqrt();
        assert!((s.std_dev() - sd_expected).abs() < 1e-12, "{}", s.std_dev());
    }

    #[test]
    fn merge_equals_pushing_everything() {
        let xs = [0.3, -1.2, 4.4, 2.0, 2.1, -0.7, 9.9];
        let mut all = RunningStats::new();
        xs.iter().for_each(|&x| all.push(x));
        let mut a = RunningStats::new();
        let mut b = RunningStats::new();
        xs[..3].iter().for_each(|&x| a.push(x));
        xs[3..].iter().for_each(|&x| b.push(x));
        a.merge(&b);
        assert_eq!(a.count(), all.count());
        assert!((a.mean() - all.mean()).abs() < 1e-12);
        assert!((a.variance() - all.variance()).abs() < 1e-12);
        let mut empty = RunningStats::new();
        empty.merge(&all);
        assert_eq!(empty, all);
        empty.merge(&RunningStats::new());
        assert_eq!(empty, all);
    }

    #[test]
    fn median_odd_even_empty_nan() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut [-1.0]), Some(-1.0));
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [1.0, f64::NAN]), None);
    }

    #[test]
    fn normal_quantile_known_values() {
        assert!((normal_quantile(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((normal_quantile(0.5)).abs() < 1e-15);
        assert!((normal_quantile(0.001) + 3.090_232_306).abs() < 1e-8);
        assert!(normal_quantile(0.0).is_nan());
        assert!(normal_quantile(1.0).is_nan());
    }

    #[test]
    fn chi_squared_quantile_against_tables() {
        // (p, ν, tabulated value, allowed relative error)
        let table = [
            (0.95, 1.0, 3.841, 2e-4),
            (0.95, 2.0, 5.991, 2e-4),
            (0.95, 3.0, 7.815, 6e-3),
            (0.95, 4.0, 9.488, 4e-3),
            (0.95, 10.0, 18.307, 1.5e-3),
            (0.95, 30.0, 43.773, 5e-4),
            (0.99, 10.0, 23.209, 3e-3),
            (0.05, 10.0, 3.940, 5e-3),
        ];
        for (p, dof, expected, rel) in table {
            let got = chi_squared_quantile(p, dof);
            assert!(
                ((got - expected) / expected).abs() < rel,
                "chi2_{p}({dof}) = {got}, table {expected}"
            );
        }
    }

    #[test]
    fn chi_squared_quantile_rejects_bad_arguments() {
        assert!(chi_squared_quantile(0.0, 4.0).is_nan());
        assert!(chi_squared_quantile(1.0, 4.0).is_nan());
        assert!(chi_squared_quantile(0.95, 0.0).is_nan());
        assert!(chi_squared_quantile(0.95, f64::INFINITY).is_nan());
        assert!(chi_squared_quantile(f64::NAN, 4.0).is_nan());
    }
}
