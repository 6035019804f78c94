//! Overlapping Allan and Hadamard deviations from cumulative sums, on an octave grid.
//!
//! The samples are rate-like values y_i (volts for a channel), one every τ₀ = 1/rate.
//! One pass builds the prefix sums S_k = Σ_{i<k} (y_i − y₀) (the phase x_k = τ₀·S_k of NIST
//! SP 1065 §1.6, offset by y₀ so the sums stay small); the samples themselves are not kept,
//! so a recording is held in memory once, as its sums.
//!
//! With n samples and averaging factor m (τ = m·τ₀), the overlapping estimators are
//!
//! ```text
//!     σ²_A(τ) = 1/(2m²(n−2m+1)) · Σ_{j=0}^{n−2m}  (S_{j+2m} − 2S_{j+m} + S_j)²          (SP 1065 eq. 10)
//!     σ²_H(τ) = 1/(6m²(n−3m+1)) · Σ_{j=0}^{n−3m}  (S_{j+3m} − 3S_{j+2m} + 3S_{j+m} − S_j)²  (SP 1065 eq. 18)
//! ```
//!
//! since m·ȳ_j(m) = S_{j+m} − S_j. The Hadamard variance takes a third difference of the
//! phase, so a linear frequency drift (a ramp in y) cancels exactly; the Allan variance
//! shows it as σ_A = R·τ/√2 (IEEE Std 952-1997 C.1.5).
//!
//! The sums of squares of every octave-grid m, both kinds, are computed together on the
//! first [`CumulativeSums::variance`] of a grid m (fused, cache-blocked, on all cores: see
//! `deviation/octave.rs`) and kept with the sums; the terms are the direct loop's, bit for
//! bit, only their order of addition differs (compensated, ≈1e-15 relative).

mod octave;

use std::sync::OnceLock;

use octave::Level;

use crate::error::{ProcedureError, Result};

/// Which overlapping two-sample statistic to compute.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviationKind {
    /// Overlapping Allan deviation (SP 1065 eq. 10): second difference of the phase.
    Allan,
    /// Overlapping Hadamard deviation (SP 1065 eq. 18): third difference, rejects linear drift.
    Hadamard,
}

impl DeviationKind {
    /// Number of τ-long averages one term spans (2 for Allan, 3 for Hadamard).
    pub fn span(self) -> usize {
        match self {
            Self::Allan => 2,
            Self::Hadamard => 3,
        }
    }

    /// Lowercase name, as serialised.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Allan => "allan",
            Self::Hadamard => "hadamard",
        }
    }
}

/// The prefix sums of one channel's recording, and its sample rate.
#[derive(Clone, Debug)]
pub struct CumulativeSums {
    sums: Vec<f64>,
    rate_hz: f64,
    /// Σ of squared differences (Allan, Hadamard) per octave-grid level m = 2^k, computed
    /// once by [`CumulativeSums::compute_octave_grid`].
    octave: OnceLock<Vec<(f64, f64)>>,
}

/// Equal sums at an equal rate (whether the octave grid was computed yet does not matter).
impl PartialEq for CumulativeSums {
    fn eq(&self, other: &Self) -> bool {
        self.sums == other.sums && self.rate_hz == other.rate_hz
    }
}

impl CumulativeSums {
    /// Builds the sums in one pass over `samples` (rate-like values, e.g. volts) taken at
    /// `rate_hz` (see [`SumsBuilder`]; `channel` names the channel in errors).
    ///
    /// Errors if the rate is not finite and positive, a sample is not finite, or there are
    /// fewer than 2 samples.
    pub fn from_samples<I>(samples: I, rate_hz: f64, channel: usize) -> Result<Self>
    where
        I: IntoIterator<Item = f64>,
    {
        let iter = samples.into_iter();
        let mut builder = SumsBuilder::new(rate_hz, channel)?;
        builder.reserve(iter.size_hint().0);
        for y in iter {
            builder.push(y)?;
        }
        builder.finish()
    }

    /// Number of samples n.
    pub fn len(&self) -> usize {
        self.sums.len() - 1
    }

    /// Always false: construction needs at least 2 samples.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Sample rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The octave grid m = 1, 2, 4, … up to the largest m with at least one full term
    /// (span·m ≤ n).
    pub fn octave_grid(&self, kind: DeviationKind) -> Vec<usize> {
        let n = self.len();
        std::iter::successors(Some(1usize), |m| m.checked_mul(2))
            .take_while(|m| m.saturating_mul(kind.span()) <= n)
            .collect()
    }

    /// The first `count` non-overlapping m-averages (S_{(k+1)m} − S_{km})/m, less y₀ (for
    /// the noise identification, which ignores a constant); fewer if the recording ends.
    pub fn block_means(&self, m: usize, count: usize) -> Vec<f64> {
        let m = m.max(1);
        (0..count)
            .take_while(|k| (k + 1) * m < self.sums.len())
            .map(|k| (self.sums[(k + 1) * m] - self.sums[k * m]) / m as f64)
            .collect()
    }

    /// Computes (once; later calls return at once) the sums of squares of both kinds at
    /// every m of the octave grid, on all cores; [`CumulativeSums::variance`] at a grid m
    /// then reads them. Called by the first such `variance`; callers that time the phases
    /// call it themselves.
    pub fn compute_octave_grid(&self) {
        self.octave_sums();
    }

    fn octave_sums(&self) -> &[(f64, f64)] {
        self.octave.get_or_init(|| {
            let levels: Vec<Level> = self
                .octave_grid(DeviationKind::Allan)
                .into_iter()
                .filter_map(|m| Level::new(self.len(), m))
                .collect();
            octave::octave_sums(&self.sums, &levels)
        })
    }

    /// The variance σ²(m·τ₀) of `kind` and its number of terms, or `None` if m = 0 or the
    /// recording is shorter than one term.
    pub fn variance(&self, kind: DeviationKind, m: usize) -> Option<(f64, usize)> {
        let n = self.len();
        if m == 0 || m.checked_mul(kind.span())? > n {
            return None;
        }
        let level = Level::new(n, m)?;
        let hadamard = kind == DeviationKind::Hadamard;
        let (acc, terms) = if m.is_power_of_two() {
            // On the octave grid (2m ≤ n holds: span·m ≤ n).
            let (a, h) = self.octave_sums()[m.trailing_zeros() as usize];
            if hadamard {
                (h, level.hadamard_terms)
            } else {
                (a, level.allan_terms)
            }
        } else if hadamard {
            (
                octave::level_sum(&self.sums, &level, true),
                level.hadamard_terms,
            )
        } else {
            (
                octave::level_sum(&self.sums, &level, false),
                level.allan_terms,
            )
        };
        let mf = m as f64;
        // SP 1065 eq. 10: 1/(2m²(n−2m+1)); eq. 18: 1/(6m²(n−3m+1)).
        let norm = match kind {
            DeviationKind::Allan => 2.0,
            DeviationKind::Hadamard => 6.0,
        };
        Some((acc / (norm * mf * mf * terms as f64), terms))
    }
}

/// The running prefix sum S_k = Σ_{i<k} (y_i − y₀) with Kahan compensation (Kahan 1965),
/// y₀ the first sample: one step per sample, the same arithmetic wherever the sums are built.
#[derive(Clone, Copy, Debug, Default)]
struct PrefixSum {
    origin: Option<f64>,
    sum: f64,
    carry: f64,
}

impl PrefixSum {
    /// The next sum S_{k+1} after sample y_k.
    #[inline]
    fn next(&mut self, y: f64) -> f64 {
        let y0 = *self.origin.get_or_insert(y);
        // Kahan summation of y − y₀.
        let term = (y - y0) - self.carry;
        let next = self.sum + term;
        self.carry = (next - self.sum) - term;
        self.sum = next;
        next
    }
}

/// Builds [`CumulativeSums`] one sample at a time (e.g. while reading a file), so the
/// samples are never held besides their sums.
#[derive(Clone, Debug)]
pub struct SumsBuilder {
    sums: Vec<f64>,
    rate_hz: f64,
    channel: usize,
    prefix: PrefixSum,
}

impl SumsBuilder {
    /// A builder for samples at `rate_hz`; `channel` names the channel in errors.
    /// Errors if the rate is not finite and positive.
    pub fn new(rate_hz: f64, channel: usize) -> Result<Self> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(ProcedureError::InvalidArgument {
                field: "rate_hz",
                reason: "must be finite and positive",
            });
        }
        Ok(Self {
            sums: vec![0.0],
            rate_hz,
            channel,
            prefix: PrefixSum::default(),
        })
    }

    /// Reserves room for `additional` more samples.
    pub fn reserve(&mut self, additional: usize) {
        self.sums.reserve(additional);
    }

    /// Appends one sample; errors (naming its index) if it is not finite.
    pub fn push(&mut self, y: f64) -> Result<()> {
        if !y.is_finite() {
            return Err(ProcedureError::NonFinite {
                what: "sample",
                channel: self.channel,
                index: Some(self.sums.len() - 1),
            });
        }
        let next = self.prefix.next(y);
        self.sums.push(next);
        Ok(())
    }

    /// Appends `samples` (the continuation of the recording, e.g. read by another thread),
    /// as many [`SumsBuilder::push`]es: the same sums bit for bit. `samples` is consumed
    /// from its end and shrunk as it goes, so the sums and the samples together never hold
    /// much more than one f64 per sample (the freed pages go back to the system).
    /// Errors (naming the index) at a sample that is not finite.
    pub fn append_samples(&mut self, mut samples: Vec<f64>) -> Result<()> {
        /// Samples moved between two shrinks (512 KiB).
        const STEP: usize = 1 << 16;
        if let Some(i) = samples.iter().position(|y| !y.is_finite()) {
            return Err(ProcedureError::NonFinite {
                what: "sample",
                channel: self.channel,
                index: Some(self.len() + i),
            });
        }
        self.sums.reserve_exact(samples.len());
        samples.reverse();
        // The running state in locals (not behind `&mut self`): the Kahan step's latency
        // alone sets the pace.
        let mut prefix = self.prefix;
        while !samples.is_empty() {
            let keep = samples.len().saturating_sub(STEP);
            self.sums
                .extend(samples[keep..].iter().rev().map(|&y| prefix.next(y)));
            samples.truncate(keep);
            samples.shrink_to_fit();
        }
        self.prefix = prefix;
        Ok(())
    }

    /// Samples pushed so far.
    pub fn len(&self) -> usize {
        self.sums.len() - 1
    }

    /// Whether no sample was pushed.
    pub fn is_empty(&self) -> bool {
        self.sums.len() == 1
    }

    /// The sums; errors if fewer than 2 samples were pushed.
    pub fn finish(self) -> Result<CumulativeSums> {
        if self.sums.len() < 3 {
            return Err(ProcedureError::TooFewCycles {
                stage: "noise recording",
                channel: self.channel,
                cycles: self.sums.len() - 1,
                required: 2,
            });
        }
        Ok(CumulativeSums {
            sums: self.sums,
            rate_hz: self.rate_hz,
            octave: OnceLock::new(),
        })
    }
}
