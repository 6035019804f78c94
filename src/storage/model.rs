//! What the station writes into the database and the views it reads back.
//!
//! The views ([`CoefficientsView`], [`RunSummary`], [`RunDetail`], [`DeviceSummary`]) are
//! serialized with serde and their JSON is a contract shared by the CLI and the HTTP API:
//! renaming or removing a field is a breaking change.

use serde::{Deserialize, Serialize};
use strapcal_drivers::SerialNumber;

use super::{
    AccelerometerEstimateView, GyroEstimateView, NewSensorSet, NvmState, NvmView, SensorSetView,
};

/// A device as identified by the station when it connects to a board.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceInfo {
    /// The block's serial number.
    pub serial: SerialNumber,
    /// Firmware version reported by the board.
    pub firmware_version: String,
    /// ADC channel names, in channel-index order.
    pub channel_names: Vec<String>,
    /// ADC resolution, in bits.
    pub adc_bits: u8,
    /// ADC full-scale input, in volts.
    pub adc_full_scale_v: f64,
}

/// The reference instrument used for a run.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceRecord {
    /// Instrument identification (make, model, serial).
    pub instrument: String,
    /// Calibration certificate of the instrument.
    pub certificate: String,
    /// The reference value applied, in volts.
    pub value_v: f64,
    /// Uncertainty of the reference value, in volts.
    pub u_v: f64,
}

/// A run about to start.
#[derive(Debug, Clone, PartialEq)]
pub struct NewRun {
    /// Serial of the block under calibration; the device must have been upserted first.
    pub serial: SerialNumber,
    /// Procedure name, e.g. `"channels"`.
    pub procedure: String,
    /// When the run started.
    pub started_at: chrono::DateTime<chrono::Utc>,
    /// Which station ran it.
    pub station_id: String,
    /// Who ran it.
    pub operator: String,
    /// The whole configuration used, as TOML text.
    pub config_toml: String,
    /// The reference instrument used.
    pub reference: ReferenceRecord,
    /// Version of the station software.
    pub software_version: String,
    /// Where the board was, e.g. `"serial:/dev/pts/3"`.
    pub board: String,
}

/// Status of a run. Only `Running` runs may change.
///
/// A run ends `Passed`, `Failed` or `Aborted` when its station finishes it (a signal to the
/// station aborts it, reason "interrupted by SIGINT"), or `Interrupted` when its station died
/// without finishing it: a later station start finds its lease expired
/// ([`Store::interrupt_expired_runs`](super::Store::interrupt_expired_runs)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, sqlx::Type)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum RunStatus {
    /// Started and not finished yet; its station renews the run's lease while it runs.
    Running,
    /// Finished: with a coefficient set (calibrations) or with its analysis (noise runs).
    Passed,
    /// Finished without a coefficient set; see the run's reason.
    Failed,
    /// Stopped before the end by its station; see the run's reason.
    Aborted,
    /// Its station stopped without finishing it (killed, crashed, lost power): the lease
    /// expired. Its partial measurements and events are kept; see the run's reason.
    Interrupted,
}

impl RunStatus {
    /// The status as stored and serialized: `"running"`, `"passed"`, `"failed"`, `"aborted"`
    /// or `"interrupted"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Passed => "passed",
            Self::Failed => "failed",
            Self::Aborted => "aborted",
            Self::Interrupted => "interrupted",
        }
    }
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One measured quantity of a run, with its limits and verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow)]
pub struct MeasurementRecord {
    /// Procedure step that measured it.
    pub step: String,
    /// Channel name, if the measurement belongs to one channel.
    pub channel: Option<String>,
    /// Quantity name.
    pub name: String,
    /// Measured value, in `unit`.
    pub value: f64,
    /// Unit of `value`, `u` and the limits.
    pub unit: String,
    /// Uncertainty of `value`, in `unit`.
    pub u: f64,
    /// Lower acceptance limit, in `unit`.
    pub lower_limit: Option<f64>,
    /// Upper acceptance limit, in `unit`.
    pub upper_limit: Option<f64>,
    /// `"pass"`, `"marginal"` or `"fail"`, if judged.
    pub verdict: Option<String>,
}

/// Something notable that happened during a run, stamped when it happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow)]
pub struct RunEvent {
    /// When it happened (RFC 3339 UTC with microseconds, as stored): set by
    /// [`RunEvent::new`] when the event is created, stored as is.
    pub at: String,
    /// Procedure step it happened in.
    pub step: String,
    /// Channel name, if it concerns one channel.
    pub channel: Option<String>,
    /// Kind, e.g. `"stage_rejected"`, `"plan"`, `"link"`.
    pub kind: String,
    /// Human-readable message.
    pub message: String,
}

impl RunEvent {
    /// An event happening now.
    pub fn new(
        step: impl Into<String>,
        channel: Option<String>,
        kind: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            at: super::now_text(),
            step: step.into(),
            channel,
            kind: kind.into(),
            message: message.into(),
        }
    }
}

/// A stored [`RunEvent`], as read back. Serialized flat: `at`, `step`, `channel`, `kind`,
/// `message` (`at` is the event's own time, see [`RunEvent::at`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow)]
pub struct StoredEvent {
    /// The event.
    #[serde(flatten)]
    #[sqlx(flatten)]
    pub event: RunEvent,
}

/// Offset and gain of one ADC channel, with uncertainties.
///
/// A corrected reading is `(v_nominal - offset_v) / gain`, where `v_nominal` is the reading
/// converted to volts with the nominal ADC scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow)]
pub struct ChannelCoefficientRecord {
    /// Channel index on the ADC.
    pub index: u32,
    /// Channel name.
    pub name: String,
    /// Offset, in volts.
    pub offset_v: f64,
    /// Uncertainty of the offset, in volts.
    pub offset_u_v: f64,
    /// Gain, dimensionless (1 is nominal).
    pub gain: f64,
    /// Uncertainty of the gain, dimensionless.
    pub gain_u: f64,
}

/// The coefficients a passed run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct NewCoefficientSet {
    /// Kind of set: `"channel"` (later `"accelerometer"`, `"gyro"`).
    pub kind: String,
    /// Per-channel coefficients.
    pub channels: Vec<ChannelCoefficientRecord>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunOutcome {
    /// Passed: its coefficient set becomes the device's current set of that kind.
    Passed(NewCoefficientSet),
    /// Passed with sensor-level coefficients (procedure `full`): the optional channel set and
    /// every sensor set (at most one per kind) are stored and each becomes the device's current
    /// set of its kind, in the one transaction that ends the run.
    PassedSensors {
        /// The channel coefficient set, if the run produced one.
        channel: Option<NewCoefficientSet>,
        /// The accelerometer and/or gyro sets.
        sensors: Vec<NewSensorSet>,
    },
    /// Passed with a thermal set (procedure `thermal`): it is stored and becomes the device's
    /// current thermal set; the channel and sensor sets are untouched.
    PassedThermal(Box<super::ThermalSetView>),
    /// Passed without producing coefficients (a noise characterization); the current set is
    /// untouched.
    Measured,
    /// Failed; the current set is untouched.
    Failed {
        /// Why.
        reason: String,
    },
    /// Aborted; the current set is untouched.
    Aborted {
        /// Why.
        reason: String,
    },
}

/// A device's current coefficients as served to the CLI and the HTTP API: the channel set and
/// the accelerometer and gyro sets.
///
/// A corrected reading is `(v_nominal - offset_v) / gain` for each channel; the sensor
/// corrections are in [`AccelerometerEstimateView`] and [`GyroEstimateView`].
///
/// `run_id` and `calibrated_at` are those of the channel set. A device with current sensor
/// sets but no current channel set has empty `channels`, and `run_id` / `calibrated_at` of its
/// newest current sensor set. Each sensor set carries its own `run_id` and `calibrated_at`
/// (normally the same run: procedure `full` produces all three). `accelerometer` and `gyro`
/// are always serialized, `null` when the device has no such set; so is `thermal`. A device
/// with only a thermal set has `run_id` / `calibrated_at` of its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoefficientsView {
    /// The block's serial number.
    pub serial: SerialNumber,
    /// The run that produced the channel set (see above when there is none).
    pub run_id: i64,
    /// When that run ended (RFC 3339 UTC).
    pub calibrated_at: String,
    /// Per-channel coefficients, by channel index (empty without a channel set).
    pub channels: Vec<ChannelCoefficientRecord>,
    /// The current accelerometer set, if any.
    pub accelerometer: Option<SensorSetView<AccelerometerEstimateView>>,
    /// The current gyro set, if any.
    pub gyro: Option<SensorSetView<GyroEstimateView>>,
    /// The current thermal set (procedure `thermal`), if any; always `null` in a run's
    /// [`RunDetail::coefficients`] (see `Store::run_thermal_set`).
    #[serde(default)]
    pub thermal: Option<super::ThermalSetRecord>,
    /// The block's NVM as the station knows it: the state the latest run that touched it
    /// recorded and whether it holds this channel set (`null` if no run touched it; always
    /// `null` in a run's [`RunDetail::coefficients`]).
    pub nvm: Option<NvmView>,
    /// The latest write of the block's whole model (protocol v2, `docs/nvm.md`): when, which
    /// slot, its CRC, and whether the block reported it active (`null`: never written;
    /// always `null` in a run's [`RunDetail::coefficients`]).
    #[serde(default)]
    pub model: Option<super::ModelWriteView>,
    /// The latest acceptance of the compensated block (`accepted` with the reasons; `null`:
    /// never tested; always `null` in a run's [`RunDetail::coefficients`]).
    #[serde(default)]
    pub acceptance: Option<super::AcceptanceView>,
}

/// One run, as listed in a device's history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Run id.
    pub id: i64,
    /// The block's serial number.
    pub serial: SerialNumber,
    /// Procedure name.
    pub procedure: String,
    /// Run status.
    pub status: RunStatus,
    /// Why it failed or was aborted.
    pub reason: Option<String>,
    /// When it started (RFC 3339 UTC).
    pub started_at: String,
    /// When it ended (RFC 3339 UTC), if it did.
    pub ended_at: Option<String>,
    /// Which station ran it.
    pub station_id: String,
    /// Who ran it.
    pub operator: String,
    /// Station software version.
    pub software_version: String,
    /// Reference instrument identification.
    pub reference_instrument: String,
    /// Reference instrument certificate.
    pub reference_certificate: String,
    /// Reference value applied, in volts.
    pub reference_value_v: f64,
    /// Uncertainty of the reference value, in volts.
    pub reference_u_v: f64,
    /// Where the board was.
    pub board: String,
    /// The coefficient set it produced, if it passed.
    pub coefficient_set_id: Option<i64>,
    /// Whether that set is the device's current set of its kind.
    pub is_current: bool,
    /// Kinds of the sensor sets it produced (`"accelerometer"`, `"gyro"`), sorted.
    pub sensor_sets: Vec<String>,
    /// Number of measurements recorded.
    pub measurements: i64,
    /// Number of measurements with verdict `"fail"`.
    pub failed_measurements: i64,
    /// What it left in the block's NVM (`null` if it never wrote the NVM).
    pub nvm_state: Option<NvmState>,
}

/// Everything recorded about one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunDetail {
    /// The run's summary.
    pub run: RunSummary,
    /// The whole configuration used, as TOML text.
    pub config_toml: String,
    /// Measurements, in recording order.
    pub measurements: Vec<MeasurementRecord>,
    /// Events, in recording order.
    pub events: Vec<StoredEvent>,
    /// The channel coefficient set it produced, if any; its `accelerometer` and `gyro` are
    /// those of this run too.
    pub coefficients: Option<CoefficientsView>,
    /// The accelerometer set it produced, if any.
    pub accelerometer: Option<SensorSetView<AccelerometerEstimateView>>,
    /// The gyro set it produced, if any.
    pub gyro: Option<SensorSetView<GyroEstimateView>>,
}

/// One device, as listed on the station overview.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceSummary {
    /// The block's serial number.
    pub serial: SerialNumber,
    /// Firmware version last reported.
    pub firmware_version: String,
    /// When the station first saw it (RFC 3339 UTC).
    pub first_seen: String,
    /// When its latest run started (RFC 3339 UTC).
    pub last_run_at: Option<String>,
    /// Status of its latest run.
    pub last_status: Option<RunStatus>,
    /// The run of its current coefficients, as [`CoefficientsView::run_id`]: the run of the
    /// current channel set, else of the newest current sensor set.
    pub current_run_id: Option<i64>,
    /// Number of runs.
    pub runs: i64,
    /// The block's NVM as the station knows it (`null` if no run touched it).
    pub nvm: Option<NvmView>,
}
