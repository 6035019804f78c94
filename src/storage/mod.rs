//! The station database: devices, calibration runs, their measurements and events, and the
//! coefficient sets passed runs produced, in SQLite through sqlx.
//!
//! Two kinds of sets: the channel set (`coefficient_sets` / `coefficients`, at most one per
//! run) and the sensor sets (`sensor_sets` / `sensor_parameters`, at most one accelerometer
//! and one gyro set per run, the estimate as the versioned JSON of [`AccelerometerEstimateView`] /
//! [`GyroEstimateView`]).
//!
//! History is append-only. Coefficient sets, sensor sets, coefficients and measurements are
//! never updated or deleted (triggers in `migrations/` refuse it); a run changes only its
//! status, end time, reason, NVM state ([`NvmState`]) and lease heartbeat, and only while it
//! is running (a run whose station died is found by its expired lease and marked
//! `interrupted`, see `lease.rs`); each device has one *current*
//! set per kind (channel, accelerometer, gyro), moved by [`Store::finish_run`] when a run
//! passes.
//!
//! Thermal sets (procedure `thermal`: every parameter as a polynomial in temperature, the
//! versioned JSON of [`ThermalSetView`]) are in `thermal_sets`, one per run, with a current
//! one per device (`thermal.rs`).
//!
//! Users, API tokens, sessions, device notes and the audit log are in `users.rs`; every
//! mutation there writes its audit row in its own transaction. Certificate sign-offs are in
//! `signoff.rs`, audited the same way.
//!
//! Every write that touches more than one row runs in one `BEGIN IMMEDIATE` transaction, so
//! several boards can be calibrated concurrently against one database file (WAL journal, 5 s
//! busy timeout).

mod acceptance;
mod devices;
mod drift;
mod error;
mod lease;
mod model;
mod model_sources;
mod model_writes;
mod noise;
mod noise_chunks;
mod nvm;
mod populate;
mod read;
mod segments;
mod sensor_model;
mod signoff;
mod thermal;
mod thermal_model;
mod users;
mod write;

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions};

pub use acceptance::AcceptanceView;
pub use devices::{DevicePage, DeviceQuery, StationStatus};
pub use drift::{DriftCoefficient, DriftPoint, MAX_DRIFT_POINTS};
pub use error::StorageError;
pub use lease::{DEFAULT_HEARTBEAT_INTERVAL, DEFAULT_LEASE_EXPIRY, InterruptedRun, RunLease};
pub use model::{
    ChannelCoefficientRecord, CoefficientsView, DeviceInfo, DeviceSummary, MeasurementRecord,
    NewCoefficientSet, NewRun, ReferenceRecord, RunDetail, RunEvent, RunOutcome, RunStatus,
    RunSummary, StoredEvent,
};
pub use model_sources::{ModelSources, StoredSetId, channel_set_json, sha256};
pub use model_writes::{ModelWriteView, NewModelWrite};
pub use noise::{NoiseChannelRecord, NoiseChannelView, NoiseRecording, NoiseTermView};
pub use noise_chunks::{CHUNK_SAMPLES, NoiseChunk, NoiseRecordingHeader, RecordedChannel};
pub use nvm::{NvmState, NvmView};
pub use populate::{
    DEFAULT_BATCH_DEVICES, MAX_POPULATED_DEVICES, PopulateProgress, PopulateSpec, SERIAL_DIGITS,
    populated_serial,
};
pub use read::SensorSetPair;
pub use sensor_model::{
    AccelerometerEstimateView, GyroEstimateView, NewSensorSet, ParameterView, ResidualView,
    SENSOR_SET_VERSION, SensorSetView, accel_model_name,
};
pub use signoff::{SignOff, SignOffOutcome};
pub use thermal::ThermalSetRecord;
pub use thermal_model::{
    CompensationView, NamedEvaluation, ProbeSoakView, SetpointView, THERMAL_SET_VERSION,
    TemperatureSensorView, ThermalGroupView, ThermalSetView,
};
pub use users::{
    AuditEntry, DeviceNote, MAX_NOTE_BYTES, NewAudit, RevokeOutcome, SessionRecord, TokenView,
    UserRecord, UserView,
};

/// How long a connection waits for another writer before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// Most connections a file-backed store keeps open for writing.
const MAX_CONNECTIONS: u32 = 8;

/// Read-only connections a file-backed store keeps by default ([`Store::open_with_readers`]).
pub const DEFAULT_READ_CONNECTIONS: u32 = 4;

/// How long a read waits for a free read connection before it gives up
/// ([`StorageError::is_busy`]): the server answers `503` rather than queue without bound.
const READ_ACQUIRE_TIMEOUT: Duration = Duration::from_secs(2);

/// The station database. Cheap to clone: clones share its two connection pools, one for
/// writes and one of read-only connections for reads (WAL: readers never wait for the
/// writer), so that a burst of reads cannot starve a calibration's writes, nor the other way.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    reader: SqlitePool,
}

impl Store {
    /// Opens (creating it if missing) the database file at `path` and migrates it to the
    /// current schema.
    pub async fn open(path: &Path) -> Result<Store, StorageError> {
        Self::open_with_readers(path, DEFAULT_READ_CONNECTIONS).await
    }

    /// [`Store::open`] with `readers` read-only connections (at least 1).
    pub async fn open_with_readers(path: &Path, readers: u32) -> Result<Store, StorageError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .foreign_keys(true)
            .busy_timeout(BUSY_TIMEOUT);
        let pool = SqlitePoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .acquire_timeout(BUSY_TIMEOUT * 2)
            .connect_with(options)
            .await
            .map_err(|source| StorageError::Open {
                path: path.to_owned(),
                source,
            })?;
        let pool = Self::migrated(pool, &path.display().to_string()).await?;
        let read_options = SqliteConnectOptions::new()
            .filename(path)
            .read_only(true)
            .foreign_keys(true)
            .busy_timeout(BUSY_TIMEOUT);
        let reader = SqlitePoolOptions::new()
            .max_connections(readers.max(1))
            .acquire_timeout(READ_ACQUIRE_TIMEOUT)
            .connect_with(read_options)
            .await
            .map_err(|source| StorageError::Open {
                path: path.to_owned(),
                source,
            })?;
        Ok(Store { pool, reader })
    }

    /// Opens a fresh, empty in-memory database (one connection, kept for the store's life).
    pub async fn open_in_memory() -> Result<Store, StorageError> {
        let location = ":memory:";
        let options = SqliteConnectOptions::from_str("sqlite::memory:")
            .map_err(|source| StorageError::Open {
                path: location.into(),
                source,
            })?
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .idle_timeout(None)
            .max_lifetime(None)
            .connect_with(options)
            .await
            .map_err(|source| StorageError::Open {
                path: location.into(),
                source,
            })?;
        let pool = Self::migrated(pool, location).await?;
        Ok(Store {
            reader: pool.clone(),
            pool,
        })
    }

    async fn migrated(pool: SqlitePool, location: &str) -> Result<SqlitePool, StorageError> {
        sqlx::migrate!("./migrations")
            .run(&pool)
            .await
            .map_err(|source| StorageError::Migrate {
                location: location.to_owned(),
                source,
            })?;
        Ok(pool)
    }

    /// Closes every connection (checkpointing the WAL). Other clones become unusable.
    pub async fn close(&self) {
        self.reader.close().await;
        self.pool.close().await;
    }
}

/// Now, as stored: RFC 3339 UTC with microseconds, so that text order is time order.
fn now_text() -> String {
    timestamp_text(chrono::Utc::now())
}

fn timestamp_text(at: chrono::DateTime<chrono::Utc>) -> String {
    at.to_rfc3339_opts(chrono::SecondsFormat::Micros, true)
}
