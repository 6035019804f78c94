//! The crate's error type: which input was unusable, and where.
//!
//! Every function that takes measured data validates it and returns a [`ProcedureError`]
//! instead of panicking, so a bad acquisition (a channel that produced NaN, a stage cut short)
//! becomes an operator-readable message rather than a crashed station.

use thiserror::Error;

/// Result alias for this crate.
pub type Result<T, E = ProcedureError> = std::result::Result<T, E>;

/// Why a calibration computation could not be carried out.
///
/// Messages name the quantity and the place (channel, stage, sample) so the station can show
/// them to the operator unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ProcedureError {
    /// A collection that must not be empty was empty.
    #[error("{what}: empty (need at least one)")]
    Empty {
        /// What was empty, e.g. "channels" or "stages".
        what: &'static str,
    },
    /// Two inputs disagree on how many channels there are.
    #[error("{what}: expected {expected} channels, got {got}")]
    ChannelCountMismatch {
        /// Which input had the wrong channel count.
        what: &'static str,
        /// The channel count set by the other inputs.
        expected: usize,
        /// The channel count found.
        got: usize,
    },
    /// A stage holds fewer complete cycles than the computation needs.
    #[error("channel {channel}: {cycles} complete cycle(s) in {stage}, need at least {required}")]
    TooFewCycles {
        /// Which stage, e.g. "zero stage", "reference stage", "pilot".
        stage: &'static str,
        /// The first channel found short.
        channel: usize,
        /// Complete cycles found.
        cycles: usize,
        /// Complete cycles required.
        required: usize,
    },
    /// A value that must be finite was NaN or infinite.
    #[error(
        "channel {channel}: non-finite {what}{}",
        .index.map(|i| format!(" #{i}")).unwrap_or_default()
    )]
    NonFinite {
        /// Which quantity, e.g. "sample" or "zero stage cycle mean".
        what: &'static str,
        /// The channel.
        channel: usize,
        /// 0-based index of the offending value among its kind (sample in the stage, cycle,
        /// stage), if it has one.
        index: Option<usize>,
    },
    /// A configuration or argument is out of its valid range.
    #[error("invalid {field}: {reason}")]
    InvalidArgument {
        /// The offending field or argument.
        field: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// The reference (certificate) value is unusable.
    #[error("invalid reference: {reason}")]
    InvalidReference {
        /// Why it is unusable.
        reason: &'static str,
    },
    /// A channel's coefficients cannot be applied (zero or non-finite gain, non-finite offset).
    #[error("channel {channel}: unusable coefficients ({reason})")]
    UnusableCoefficients {
        /// The channel.
        channel: usize,
        /// What is wrong with them.
        reason: &'static str,
    },
}
