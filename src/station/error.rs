//! Why a run did not pass, naming the step and the channel.

use strapcal_procedures::ProcedureError;

use crate::storage::RunStatus;

/// A run that stopped before passing.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The board failed, refused or went away.
    #[error("step {step}: {source}")]
    Board {
        /// Procedure step.
        step: String,
        /// Driver error.
        #[source]
        source: strapcal_drivers::Error,
    },
    /// A channel's samples reached full scale.
    #[error(
        "step {step}, channel {channel}: saturated ({count} samples at the ADC's full-scale code)"
    )]
    Saturated {
        /// Procedure step.
        step: String,
        /// Channel name.
        channel: String,
        /// Saturated samples seen.
        count: u64,
    },
    /// A gain far from 1: the reference is out of tolerance or not connected.
    #[error(
        "step {step}, channel {channel}: reference out of tolerance: measured gain {gain:.6} differs from 1 by more than {tolerance}"
    )]
    ReferenceOutOfTolerance {
        /// Procedure step.
        step: String,
        /// Channel name.
        channel: String,
        /// The gain that was measured.
        gain: f64,
        /// Configured tolerance.
        tolerance: f64,
    },
    /// The board answered with samples that do not fit its configuration.
    #[error("step {step}: {message}")]
    BadData {
        /// Procedure step.
        step: String,
        /// What is wrong.
        message: String,
    },
    /// The link lost too many samples.
    #[error(
        "step {step}: the link lost {lost} of {expected} samples (more than the configured {max_fraction})"
    )]
    LinkLoss {
        /// Procedure step.
        step: String,
        /// Samples lost.
        lost: u64,
        /// Samples expected.
        expected: u64,
        /// Configured limit.
        max_fraction: f64,
    },
    /// The math refused the data.
    #[error("step {step}: {source}")]
    Procedure {
        /// Procedure step.
        step: String,
        /// Procedure error.
        #[source]
        source: ProcedureError,
    },
    /// The rig failed, refused, timed out or the operator aborted.
    #[error("step {step}: rig {rig}: {source}")]
    Rig {
        /// Procedure step.
        step: String,
        /// Which rig.
        rig: String,
        /// Driver error.
        #[source]
        source: strapcal_drivers::Error,
    },
    /// The temperature chamber failed, refused, raised an alarm or went away.
    #[error("step {step}: chamber {chamber}: {source}")]
    Chamber {
        /// Procedure step.
        step: String,
        /// Which chamber.
        chamber: String,
        /// Driver error.
        #[source]
        source: strapcal_drivers::Error,
    },
    /// A setpoint did not soak in time: the chamber never got there, or the block never
    /// settled.
    #[error("step {step}: {message}")]
    Soak {
        /// Procedure step.
        step: String,
        /// What was measured when the time ran out.
        message: String,
    },
    /// A step that should be static (or turning steadily) kept moving.
    #[error("step {step}: {message}")]
    Moving {
        /// Procedure step.
        step: String,
        /// What moved and how much.
        message: String,
    },
    /// The block rests with another face up than the step expects.
    #[error("step {step}: {source}")]
    WrongOrientation {
        /// Procedure step.
        step: String,
        /// Expected and measured faces.
        #[source]
        source: strapcal_procedures::sensor::stillness::OrientationMismatch,
    },
    /// A sensor-level fit refused the data.
    #[error("step {step}: {source}")]
    Sensor {
        /// Procedure step.
        step: String,
        /// Why.
        #[source]
        source: strapcal_procedures::sensor::SensorError,
    },
    /// Verification failed.
    #[error("step verification: {0}")]
    VerificationFailed(String),
    /// The acceptance found the compensated block outside its specification, or its model
    /// stale or corrupted; the reasons, `; `-separated.
    #[error("not accepted: {0}")]
    NotAccepted(String),
    /// The NVM does not hold what was written.
    #[error(
        "step {step}, channel {channel}: wrote offset_v={wrote_offset_v:e}, gain={wrote_gain}; read offset_v={read_offset_v:e}, gain={read_gain}"
    )]
    ReadbackMismatch {
        /// Procedure step (`nvm_readback`, `nvm_restore_readback`).
        step: String,
        /// Channel name.
        channel: String,
        /// Offset written.
        wrote_offset_v: f64,
        /// Gain written.
        wrote_gain: f64,
        /// Offset read back.
        read_offset_v: f64,
        /// Gain read back.
        read_gain: f64,
    },
    /// The station was asked to stop (SIGINT, SIGTERM) while the run was in this step.
    #[error("{reason} (in step {step})")]
    Interrupted {
        /// Procedure step.
        step: String,
        /// Why, e.g. "interrupted by SIGINT".
        reason: String,
    },
    /// The NVM answered with the wrong number of channels.
    #[error("step {step}: wrote {wrote} channels, read {read}")]
    ReadbackLength {
        /// Procedure step (`nvm_readback`, `nvm_restore_readback`).
        step: String,
        /// Channels written.
        wrote: usize,
        /// Channels read.
        read: usize,
    },
    /// The new set did not make it into the NVM; `nvm` says what the block holds now.
    #[error("{cause}; {nvm}")]
    NvmNotCommitted {
        /// Why the new set is not verified.
        cause: Box<RunError>,
        /// What the NVM holds now (restored, or matching no stored set).
        nvm: String,
    },
    /// The station could not record the block's NVM state (nothing is written before
    /// `unverified` is recorded).
    #[error("step nvm: cannot record the NVM state {state}: {source}")]
    NvmJournal {
        /// The state that was being recorded.
        state: &'static str,
        /// Storage error.
        #[source]
        source: crate::storage::StorageError,
    },
}

impl RunError {
    /// Wraps a driver error at `step`.
    pub fn board(step: impl Into<String>) -> impl FnOnce(strapcal_drivers::Error) -> Self {
        let step = step.into();
        move |source| Self::Board { step, source }
    }

    /// Wraps a procedure error at `step`.
    pub fn procedure(step: impl Into<String>) -> impl FnOnce(ProcedureError) -> Self {
        let step = step.into();
        move |source| Self::Procedure { step, source }
    }

    /// How the run ends: aborted when the board or its link failed (gone, silent, refused a
    /// request, broke the protocol, lost samples: the measurement could not be completed),
    /// failed when the measurement completed and its result is not acceptable. An
    /// interrupted run is aborted, and so is one whose chamber failed or never soaked.
    pub fn status(&self) -> RunStatus {
        match self {
            Self::Board { .. }
            | Self::LinkLoss { .. }
            | Self::Rig { .. }
            | Self::Chamber { .. }
            | Self::Soak { .. }
            | Self::NvmJournal { .. }
            | Self::Interrupted { .. } => RunStatus::Aborted,
            Self::NvmNotCommitted { cause, .. } => cause.status(),
            _ => RunStatus::Failed,
        }
    }
}
