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
    /// An entry of an input list is unusable: a non-finite value, a vector of the wrong
    /// length, a covariance that is not square, symmetric and positive definite.
    #[error("{what} #{index}: invalid {quantity}: {reason}")]
    InvalidEntry {
        /// Which input list, e.g. "thermal point" or "probe point".
        what: &'static str,
        /// 0-based index of the entry in that list.
        index: usize,
        /// Which quantity of the entry, e.g. "covariance" or "temperature_c".
        quantity: &'static str,
        /// What is wrong with it (names the offending element).
        reason: String,
    },
    /// Too few distinct temperatures (or reference points) for a polynomial of this order.
    #[error("{what}: {got} distinct temperature(s), need at least {need} for order {order}")]
    TooFewTemperatures {
        /// Which fit, e.g. the parameter's name.
        what: String,
        /// Distinct temperatures found.
        got: usize,
        /// Distinct temperatures needed (order + 2).
        need: usize,
        /// The (largest) polynomial order asked for.
        order: usize,
    },
    /// A model was asked for a value outside the range it was calibrated over.
    #[error("{quantity} {value} {unit} is outside the calibrated range [{min}, {max}] {unit}")]
    OutsideCalibratedRange {
        /// The argument, e.g. "temperature" or "probe reading".
        quantity: &'static str,
        /// The value asked for.
        value: f64,
        /// Lower end of the usable range (calibrated range minus margin).
        min: f64,
        /// Upper end of the usable range (calibrated range plus margin).
        max: f64,
        /// Unit of all three numbers.
        unit: &'static str,
    },
    /// The data do not determine the model (singular design, no degrees of freedom).
    #[error("{what}: degenerate: {reason}")]
    Degenerate {
        /// Which fit.
        what: &'static str,
        /// What is not determined.
        reason: String,
    },
}
