//! Direct reference implementations of the overlapping Allan and Hadamard variances,
//! written straight from their definitions (NIST SP 1065 eqs. 10 and 18) with a naive
//! double loop over the frequency samples, to check the cumulative-sum implementation.
//! Shared by the tests and `benches/allan.rs` (included there by path).

/// Overlapping Allan variance at averaging factor m, from the definition
/// σ² = 1/(2m²(n−2m+1)) Σ_j [Σ_{i=j}^{j+m−1} (y_{i+m} − y_i)]². `None` if 2m > n or m = 0.
pub fn allan_variance(y: &[f64], m: usize) -> Option<f64> {
    let n = y.len();
    if m == 0 || 2 * m > n {
        return None;
    }
    let terms = n - 2 * m + 1;
    let mut outer = 0.0;
    for j in 0..terms {
        let mut inner = 0.0;
        for i in j..j + m {
            inner += y[i + m] - y[i];
        }
        outer += inner * inner;
    }
    Some(outer / (2.0 * (m * m) as f64 * terms as f64))
}

/// Overlapping Hadamard variance at averaging factor m, from the definition
/// σ² = 1/(6m²(n−3m+1)) Σ_j [Σ_{i=j}^{j+m−1} (y_{i+2m} − 2y_{i+m} + y_i)]².
pub fn hadamard_variance(y: &[f64], m: usize) -> Option<f64> {
    let n = y.len();
    if m == 0 || 3 * m > n {
        return None;
    }
    let terms = n - 3 * m + 1;
    let mut outer = 0.0;
    for j in 0..terms {
        let mut inner = 0.0;
        for i in j..j + m {
            inner += y[i + 2 * m] - 2.0 * y[i + m] + y[i];
        }
        outer += inner * inner;
    }
    Some(outer / (6.0 * (m * m) as f64 * terms as f64))
}
