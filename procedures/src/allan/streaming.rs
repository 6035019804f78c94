//! The overlapping Allan and Hadamard variances on the octave grid in one forward pass, in
//! memory independent of the recording's length.
//!
//! σ² at averaging factor m needs only the prefix sums S_j, S_{j+m}, S_{j+2m} (and S_{j+3m}
//! for Hadamard) for every j (see `deviation.rs`). So a recording kept elsewhere (a database,
//! a file) is analysed by running one forward cursor per distinct offset of
//! [`OctavePass::offsets`] (0, 1, 2, 3, 4, 6, 8, 12, … — the octave grid's m, 2m and 3m) and
//! feeding, for j = 0, 1, …, [`OctavePass::steps`]` − 1`, the prefix sums at j + offset.
//! The cursors are the caller's I/O; this type only accumulates.
//!
//! The prefix sums are of the integer ADC codes, S_k = Σ_{i<k} c_i, in wrapping `i64`
//! arithmetic: every second or third difference the estimators take is then exact (it is a
//! combination of window sums bounded by 8·m·2³¹ < 2⁶³ for n ≤ [`OctavePass::MAX_SAMPLES`]),
//! whatever the length, so 10⁸ samples lose nothing to cancellation. The squared
//! differences are added in f64 with Neumaier compensation and scaled to volts² at the end.
//! The result equals [`super::analyze`] on the volts `c_i · volts_per_code` to rounding
//! (≈1e-14 relative on recordings of minutes; tested to 1e-12).
//!
//! For the noise identification at each τ (`noise_id.rs`) the pass also keeps the first
//! [`super::MAX_MEANS`] non-overlapping m-averages of every level, the same ones the
//! in-memory analysis uses, so memory stays bounded (≤ 2¹⁶ values per level).

use super::deviation::DeviationKind;
use super::noise_id::identify;
use super::{AllanCurve, ChannelNoise, curve_from_variances, noise_from_curves};
use crate::error::{ProcedureError, Result};

/// A compensated (Neumaier) sum of non-negative terms.
#[derive(Clone, Copy, Debug, Default)]
struct Compensated {
    sum: f64,
    carry: f64,
}

impl Compensated {
    fn add(&mut self, x: f64) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.carry += (self.sum - t) + x;
        } else {
            self.carry += (x - t) + self.sum;
        }
        self.sum = t;
    }

    fn value(self) -> f64 {
        self.sum + self.carry
    }
}

/// One averaging factor m of the octave grid: where its sums sit in the fed slice, and its
/// two accumulators.
#[derive(Clone, Debug)]
struct Level {
    m: usize,
    at_m: usize,
    at_2m: usize,
    /// `None` when 3m > n (no Hadamard term at this m).
    at_3m: Option<usize>,
    allan: Compensated,
    hadamard: Compensated,
    /// The first non-overlapping m-averages (of codes), for the noise identification.
    means: Vec<f64>,
    /// How many of them to keep (`super::id_means`).
    means_wanted: usize,
}

/// Accumulates the overlapping Allan and Hadamard variances of one channel's recording of n
/// integer codes on the octave grid, fed one step j at a time with prefix sums.
#[derive(Clone, Debug)]
pub struct OctavePass {
    samples: usize,
    rate_hz: f64,
    offsets: Vec<usize>,
    levels: Vec<Level>,
    next_j: usize,
}

impl OctavePass {
    /// Longest recording accepted (2³⁰ samples, 12.4 days at 1 kHz): the differences of the
    /// wrapping prefix sums stay exact up to there for any 32-bit code.
    pub const MAX_SAMPLES: usize = 1 << 30;

    /// A pass over a recording of `samples` codes taken at `rate_hz`; `channel` names the
    /// channel in errors. Errors if the rate is not finite and positive, or `samples` is
    /// below 2 or above [`Self::MAX_SAMPLES`].
    pub fn new(samples: usize, rate_hz: f64, channel: usize) -> Result<Self> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(ProcedureError::InvalidArgument {
                field: "rate_hz",
                reason: "must be finite and positive",
            });
        }
        if samples < 2 {
            return Err(ProcedureError::TooFewCycles {
                stage: "noise recording",
                channel,
                cycles: samples,
                required: 2,
            });
        }
        if samples > Self::MAX_SAMPLES {
            return Err(ProcedureError::InvalidArgument {
                field: "samples",
                reason: "a noise recording is limited to 2^30 samples per channel",
            });
        }
        let grid: Vec<usize> = std::iter::successors(Some(1usize), |m| m.checked_mul(2))
            .take_while(|m| 2 * m <= samples)
            .collect();
        let mut offsets = vec![0];
        for &m in &grid {
            offsets.extend([m, 2 * m]);
            if 3 * m <= samples {
                offsets.push(3 * m);
            }
        }
        offsets.sort_unstable();
        offsets.dedup();
        let at = |x: usize| offsets.binary_search(&x).ok();
        let levels = grid
            .iter()
            .map(|&m| Level {
                m,
                at_m: at(m).unwrap_or_default(),
                at_2m: at(2 * m).unwrap_or_default(),
                at_3m: if 3 * m <= samples { at(3 * m) } else { None },
                allan: Compensated::default(),
                hadamard: Compensated::default(),
                means: Vec::new(),
                means_wanted: super::id_means(samples, m),
            })
            .collect();
        Ok(Self {
            samples,
            rate_hz,
            offsets,
            levels,
            next_j: 0,
        })
    }

    /// The distinct offsets, ascending and starting with 0, at which [`Self::push`] wants
    /// the prefix sums (S_{j+offset}).
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// Number of steps to feed: n − 1 (j = 0 … n − 2, the terms of m = 1).
    pub fn steps(&self) -> usize {
        self.samples - 1
    }

    /// Number of samples n of the recording.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Feeds step j (the number of steps fed so far): `sums[k]` = S_{j + offsets[k]}, the
    /// wrapping i64 sum of the first j + offsets[k] codes. Entries with j + offset > n are
    /// ignored (pass anything). Errors if `sums` has the wrong length or every step was fed.
    pub fn push(&mut self, sums: &[i64]) -> Result<()> {
        if sums.len() != self.offsets.len() {
            return Err(ProcedureError::InvalidArgument {
                field: "sums",
                reason: "one prefix sum per offset is needed",
            });
        }
        if self.next_j >= self.steps() {
            return Err(ProcedureError::InvalidArgument {
                field: "sums",
                reason: "every step of the pass was already fed",
            });
        }
        let j = self.next_j;
        let s0 = sums[0];
        for level in &mut self.levels {
            if level.means.len() < level.means_wanted && j.is_multiple_of(level.m) {
                let s1 = sums[level.at_m];
                level
                    .means
                    .push(s1.wrapping_sub(s0) as f64 / level.m as f64);
            }
            if j + 2 * level.m > self.samples {
                if level.means.len() >= level.means_wanted {
                    break;
                }
                continue;
            }
            let s1 = sums[level.at_m];
            let s2 = sums[level.at_2m];
            let d = s2.wrapping_sub(s1.wrapping_mul(2)).wrapping_add(s0) as f64;
            level.allan.add(d * d);
            if let Some(at_3m) = level.at_3m
                && j + 3 * level.m <= self.samples
            {
                let d = sums[at_3m]
                    .wrapping_sub(s2.wrapping_mul(3))
                    .wrapping_add(s1.wrapping_mul(3))
                    .wrapping_sub(s0) as f64;
                level.hadamard.add(d * d);
            }
        }
        self.next_j += 1;
        Ok(())
    }

    /// The curves and terms, in volts (`volts_per_code`), `unit` naming the terms' unit and
    /// intervals at `confidence` ∈ (0, 1). Errors if not every step was fed.
    pub fn finish(self, volts_per_code: f64, unit: &str, confidence: f64) -> Result<ChannelNoise> {
        if self.next_j != self.steps() {
            return Err(ProcedureError::InvalidArgument {
                field: "sums",
                reason: "the pass ended before its last step",
            });
        }
        if !(volts_per_code.is_finite() && volts_per_code > 0.0) {
            return Err(ProcedureError::InvalidArgument {
                field: "volts_per_code",
                reason: "must be finite and positive",
            });
        }
        let n = self.samples;
        let scale = volts_per_code * volts_per_code;
        let curve = |kind: DeviationKind| -> AllanCurve {
            let span = kind.span();
            let variances = self.levels.iter().filter_map(|l| {
                let acc = match kind {
                    DeviationKind::Allan => l.allan,
                    DeviationKind::Hadamard => l.hadamard,
                };
                (span * l.m <= n).then(|| {
                    let terms = n - span * l.m + 1;
                    let norm = match kind {
                        DeviationKind::Allan => 2.0,
                        DeviationKind::Hadamard => 6.0,
                    };
                    let mf = l.m as f64;
                    let var = acc.value() * scale / (norm * mf * mf * terms as f64);
                    (l.m, var, terms, identify(&l.means, span as u32))
                })
            });
            curve_from_variances(kind, self.rate_hz, n, confidence, variances)
        };
        let allan = curve(DeviationKind::Allan);
        let hadamard = curve(DeviationKind::Hadamard);
        Ok(noise_from_curves(n, allan, hadamard, unit))
    }
}
