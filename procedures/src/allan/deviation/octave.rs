//! The sums of squared differences behind the overlapping Allan and Hadamard variances,
//! for every averaging factor of the octave grid at once: fused, cache-blocked and parallel.
//!
//! For the prefix sums S (see `deviation.rs`) and averaging factor m the two sums are
//!
//! ```text
//!     A(m) = Σ_{j=0}^{n−2m}  (S_{j+2m} − 2S_{j+m} + S_j)²                  (SP 1065 eq. 10)
//!     H(m) = Σ_{j=0}^{n−3m}  (S_{j+3m} − 3S_{j+2m} + 3S_{j+m} − S_j)²      (SP 1065 eq. 18)
//! ```
//!
//! Each difference is evaluated exactly as written above (same operations, same order, no
//! fused multiply-add), so every term is bit for bit the term of the direct loop; only the
//! order of the additions differs:
//!
//! * **Fused**: at one m, A and H read the same S_j, S_{j+m}, S_{j+2m}; one pass over j
//!   accumulates both (four read streams for two sums instead of seven).
//! * **Lanes**: the terms go into [`LANES`] independent partial sums, SIMD vectors of the
//!   `wide` crate (no dependency between consecutive additions, no bounds checks: the slices
//!   are cut to equal length first and walked as fixed-size arrays).
//! * **Cache blocking**: j runs in blocks of [`BLOCK`]; within a block every level of the
//!   grid is done before the next block. The windows S_{j+m}, S_{j+2m} of level m are the
//!   windows S_{j+m'}, S_{j+2m'}… of the neighbouring levels (2m is the next level's m), so
//!   they are read from memory once and reused from cache by the next level, instead of
//!   once per level: the distinct offsets are 0, 2^k and 3·2^k.
//! * **Compensation**: each block's lane sums (≤ `BLOCK`/`LANES` terms each) are added to a
//!   Neumaier-compensated total per level, so the result is at least as accurate as the
//!   direct loop's single running sum.
//! * **Parallel**: j is cut into parts of [`PART`] indices, done by rayon on all cores; the
//!   parts' totals are added in part order, so the result does not depend on the number of
//!   threads or on scheduling.

use rayon::prelude::*;

/// Independent partial sums in the inner loops: one [`V`] per sum.
pub const LANES: usize = 4;

/// j-indices per cache block: every level's four windows of a block (4 × 16 KiB) stay in
/// the L1/L2 cache while the next levels reuse them.
pub const BLOCK: usize = 2048;

/// j-indices per parallel part (a multiple of [`BLOCK`]).
pub const PART: usize = 1 << 18;

/// A Neumaier-compensated sum (Neumaier 1974: the lost low part of each addition is kept).
#[derive(Clone, Copy, Debug, Default)]
pub struct Compensated {
    sum: f64,
    carry: f64,
}

impl Compensated {
    /// Adds `x`.
    #[inline]
    pub fn add(&mut self, x: f64) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.carry += (self.sum - t) + x;
        } else {
            self.carry += (x - t) + self.sum;
        }
        self.sum = t;
    }

    /// The sum.
    pub fn value(self) -> f64 {
        self.sum + self.carry
    }
}

/// One level of the grid: m and how many Allan and Hadamard terms it has (0 if none).
#[derive(Clone, Copy, Debug)]
pub struct Level {
    /// Averaging factor.
    pub m: usize,
    /// Allan terms n − 2m + 1 (j runs below this).
    pub allan_terms: usize,
    /// Hadamard terms n − 3m + 1, or 0 when 3m > n.
    pub hadamard_terms: usize,
}

impl Level {
    /// The level m of a recording of n samples, if it has at least one Allan term.
    pub fn new(n: usize, m: usize) -> Option<Self> {
        let allan_terms = (n + 1).checked_sub(m.checked_mul(2)?)?;
        if m == 0 || allan_terms == 0 {
            return None;
        }
        let hadamard_terms = m
            .checked_mul(3)
            .and_then(|m3| (n + 1).checked_sub(m3))
            .unwrap_or(0);
        Some(Self {
            m,
            allan_terms,
            hadamard_terms,
        })
    }
}

/// Four f64 lanes (two SSE2 registers on baseline x86-64, one AVX register where enabled).
type V = wide::f64x4;

/// The lanes of `x` as a vector.
#[inline(always)]
fn v(x: &[f64; LANES]) -> V {
    V::from(*x)
}

/// Σ of the squared Allan and Hadamard differences over one stretch of j: `s0` = S_j…,
/// `s1` = S_{j+m}…, `s2` = S_{j+2m}…, `s3` = S_{j+3m}…, all of the same length.
#[inline]
fn fused(s0: &[f64], s1: &[f64], s2: &[f64], s3: &[f64]) -> (f64, f64) {
    let len = s0.len();
    let (s1, s2, s3) = (&s1[..len], &s2[..len], &s3[..len]);
    let (c0, r0) = s0.as_chunks::<LANES>();
    let (c1, r1) = s1.as_chunks::<LANES>();
    let (c2, r2) = s2.as_chunks::<LANES>();
    let (c3, r3) = s3.as_chunks::<LANES>();
    let (two, three) = (V::splat(2.0), V::splat(3.0));
    let (mut acc_a, mut acc_h) = (V::ZERO, V::ZERO);
    for (((x0, x1), x2), x3) in c0.iter().zip(c1).zip(c2).zip(c3) {
        let (x0, x1, x2, x3) = (v(x0), v(x1), v(x2), v(x3));
        // SP 1065 eq. 10 and eq. 18, in the direct loop's order of operations.
        let a = x2 - two * x1 + x0;
        let h = x3 - three * x2 + three * x1 - x0;
        acc_a += a * a;
        acc_h += h * h;
    }
    let (mut tail_a, mut tail_h) = (0.0, 0.0);
    for (((x0, x1), x2), x3) in r0.iter().zip(r1).zip(r2).zip(r3) {
        let a = x2 - 2.0 * x1 + x0;
        let h = x3 - 3.0 * x2 + 3.0 * x1 - x0;
        tail_a += a * a;
        tail_h += h * h;
    }
    (
        lane_sum(acc_a.to_array()) + tail_a,
        lane_sum(acc_h.to_array()) + tail_h,
    )
}

/// Σ of the squared Allan differences over one stretch of j (`s0`, `s1`, `s2` as in
/// [`fused`]).
#[inline]
fn allan(s0: &[f64], s1: &[f64], s2: &[f64]) -> f64 {
    let len = s0.len();
    let (s1, s2) = (&s1[..len], &s2[..len]);
    let (c0, r0) = s0.as_chunks::<LANES>();
    let (c1, r1) = s1.as_chunks::<LANES>();
    let (c2, r2) = s2.as_chunks::<LANES>();
    let two = V::splat(2.0);
    let mut acc = V::ZERO;
    for ((x0, x1), x2) in c0.iter().zip(c1).zip(c2) {
        // SP 1065 eq. 10.
        let a = v(x2) - two * v(x1) + v(x0);
        acc += a * a;
    }
    let mut tail = 0.0;
    for ((x0, x1), x2) in r0.iter().zip(r1).zip(r2) {
        let a = x2 - 2.0 * x1 + x0;
        tail += a * a;
    }
    lane_sum(acc.to_array()) + tail
}

/// Σ of the squared Hadamard differences over one stretch of j (as in [`fused`]).
#[inline]
fn hadamard(s0: &[f64], s1: &[f64], s2: &[f64], s3: &[f64]) -> f64 {
    let len = s0.len();
    let (s1, s2, s3) = (&s1[..len], &s2[..len], &s3[..len]);
    let (c0, r0) = s0.as_chunks::<LANES>();
    let (c1, r1) = s1.as_chunks::<LANES>();
    let (c2, r2) = s2.as_chunks::<LANES>();
    let (c3, r3) = s3.as_chunks::<LANES>();
    let three = V::splat(3.0);
    let mut acc = V::ZERO;
    for (((x0, x1), x2), x3) in c0.iter().zip(c1).zip(c2).zip(c3) {
        // SP 1065 eq. 18.
        let h = v(x3) - three * v(x2) + three * v(x1) - v(x0);
        acc += h * h;
    }
    let mut tail = 0.0;
    for (((x0, x1), x2), x3) in r0.iter().zip(r1).zip(r2).zip(r3) {
        let h = x3 - 3.0 * x2 + 3.0 * x1 - x0;
        tail += h * h;
    }
    lane_sum(acc.to_array()) + tail
}

/// The lanes added pairwise, neighbours first (lanes 2i and 2i + 1 share a SIMD register).
#[inline]
fn lane_sum(acc: [f64; LANES]) -> f64 {
    let mut acc = acc;
    let mut step = 1;
    while step < LANES {
        for l in (0..LANES).step_by(2 * step) {
            acc[l] += acc[l + step];
        }
        step *= 2;
    }
    acc[0]
}

/// Adds level `level`'s terms for j in [lo, hi) to `a` (Allan) and `h` (Hadamard).
#[inline]
fn level_block(
    s: &[f64],
    level: &Level,
    lo: usize,
    hi: usize,
    a: &mut Compensated,
    h: &mut Compensated,
) {
    let m = level.m;
    let ja = hi.min(level.allan_terms);
    let jh = hi.min(level.hadamard_terms);
    if lo >= ja {
        return;
    }
    let at = |k: usize, end: usize| &s[lo + k * m..end + k * m];
    if lo < jh {
        let (sa, sh) = fused(at(0, jh), at(1, jh), at(2, jh), at(3, jh));
        a.add(sa);
        h.add(sh);
        if jh < ja {
            a.add(allan(
                &s[jh..ja],
                &s[jh + m..ja + m],
                &s[jh + 2 * m..ja + 2 * m],
            ));
        }
    } else {
        a.add(allan(at(0, ja), at(1, ja), at(2, ja)));
    }
}

/// The sums (A(m), H(m)) of every level in `levels` over the prefix sums `s` (length n + 1),
/// cache-blocked and in parallel (see the module doc).
pub fn octave_sums(s: &[f64], levels: &[Level]) -> Vec<(f64, f64)> {
    let Some(j_end) = levels.iter().map(|l| l.allan_terms).max() else {
        return Vec::new();
    };
    let parts: Vec<Vec<(Compensated, Compensated)>> = (0..j_end.div_ceil(PART))
        .into_par_iter()
        .map(|p| {
            let mut acc = vec![(Compensated::default(), Compensated::default()); levels.len()];
            let end = ((p + 1) * PART).min(j_end);
            let mut lo = p * PART;
            while lo < end {
                let hi = (lo + BLOCK).min(end);
                for (level, (a, h)) in levels.iter().zip(&mut acc) {
                    level_block(s, level, lo, hi, a, h);
                }
                lo = hi;
            }
            acc
        })
        .collect();
    (0..levels.len())
        .map(|k| {
            let (mut a, mut h) = (Compensated::default(), Compensated::default());
            for part in &parts {
                a.add(part[k].0.value());
                h.add(part[k].1.value());
            }
            (a.value(), h.value())
        })
        .collect()
}

/// The Allan sum A(m) (`hadamard` false) or the Hadamard sum H(m) of one level, blocked
/// and compensated like [`octave_sums`] (for an m off the grid).
pub fn level_sum(s: &[f64], level: &Level, hadamard_sum: bool) -> f64 {
    let m = level.m;
    let end = if hadamard_sum {
        level.hadamard_terms
    } else {
        level.allan_terms
    };
    let mut acc = Compensated::default();
    let mut lo = 0;
    while lo < end {
        let hi = (lo + BLOCK).min(end);
        let w = |k: usize| &s[lo + k * m..hi + k * m];
        acc.add(if hadamard_sum {
            hadamard(w(0), w(1), w(2), w(3))
        } else {
            allan(w(0), w(1), w(2))
        });
        lo = hi;
    }
    acc.value()
}
