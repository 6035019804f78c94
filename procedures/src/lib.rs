//! strapcal-procedures: the calibration math of the strapcal station. No I/O, no async, no SQL.
//!
//! The station reads raw ADC codes from a sensor block, converts them to nominal volts and
//! feeds them here; this crate turns them into calibration coefficients, uncertainties and
//! verdicts. It only takes numbers and returns numbers, so every step can be tested with
//! simulated data and replayed from a stored acquisition.
//!
//! # The two-stage channel calibration (method notes §3)
//!
//! Model per channel: v_nominal = gain·v_in + offset_v + noise. All channels are calibrated
//! at once:
//!
//! 1. **Pilot**: a short zero-input acquisition, accumulated with [`CycleAccumulator`];
//!    [`plan_cycles`] sizes N, the cycles per stage, from its noise.
//! 2. **K stages**, each a zero stage (inputs shorted) and a full-scale stage (inputs at the
//!    reference U_ref), N cycles of M samples each; [`stage_estimate`] gives ō_s, r̄_s, g_s.
//! 3. [`combine_stages`] rejects outlying stages (median/MAD), averages the rest, scales the
//!    uncertainty by the Birge ratio when the stages disagree, and propagates the
//!    uncertainties into the gain (GUM 5.1.2); [`check_reference`] flags a reference that is
//!    out of tolerance or not connected.
//! 4. [`verification_measurements`] applies the coefficients ([`apply`]) to a fresh zero and
//!    reference acquisition and judges the residuals with guard bands ([`decide`], ILAC-G8).
//!
//! # Sensor-level calibration (method notes §1, §2)
//!
//! [`sensor`] fits the accelerometer model f = S·a + b (+ χ·A·A⊥) to static positions with
//! gravity as the reference, and the gyro model ω_meas = M·ω + b + G·a to static positions
//! (Earth rate removed) and rate-table segments, with full covariances, and turns the
//! estimates into guard-banded measurements against the datasheet limits
//! ([`sensor::SensorModel`]).
//!
//! # Thermal calibration
//!
//! [`thermal`] turns per-temperature parameter estimates (soak setpoints or heating and
//! cooling ramps, full covariances) into a polynomial in T per parameter with a measured
//! hysteresis term, by joint generalized least squares with errors in the temperature; it
//! evaluates the model with its covariance inside the calibrated range only, verifies
//! held-out temperatures, calibrates the block's temperature sensor against the reference
//! probe, and detects soak from the temperature and bias trends.
//!
//! # Design goals
//!
//! * No I/O, no async, no dependency on other strapcal crates (only `serde`, `thiserror`,
//!   and `nalgebra` for the sensor-level fits).
//! * No panics on input: empty data, zero counts and non-finite values are
//!   [`ProcedureError`]s naming what and where.
//! * Units in names (`_v` volts, `_s` seconds); uncertainties are standard uncertainties
//!   (k = 1) unless called expanded.
//! * [`CycleAccumulator::push`] is on the ingest hot path and does not allocate.

pub mod allan;
pub mod channel;
pub mod combine;
pub mod cycles;
pub mod error;
pub mod plan;
pub mod robust;
pub mod sensor;
pub mod stats;
pub mod thermal;
pub mod verdict;
pub mod verify;

pub use channel::{
    ChannelCombination, ChannelEstimate, CombinedEstimates, Reference, StageEstimate, apply,
    check_reference, combine_stages, stage_estimate,
};
pub use combine::{Combination, combine_values};
pub use cycles::{CycleAccumulator, StageData};
pub use error::{ProcedureError, Result};
pub use plan::{CyclePlan, CyclePlanConfig, plan_cycles};
pub use robust::{OutlierRule, Rejection};
pub use stats::{RunningStats, chi_squared_quantile, median, normal_quantile};
pub use verdict::{Limits, Measurement, Verdict, decide};
pub use verify::{VerificationLimits, verification_measurements};
