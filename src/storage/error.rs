//! Errors of the station database, each naming what was being done and where.

use std::path::PathBuf;

use strapcal_drivers::SerialNumber;

use super::RunStatus;

/// Why a storage operation failed.
#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    /// The database file could not be opened or created.
    #[error("cannot open the station database {}", path.display())]
    Open {
        /// The database file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: sqlx::Error,
    },
    /// The schema migrations could not be applied.
    #[error("cannot bring the station database {location} to the current schema")]
    Migrate {
        /// The database file, or `":memory:"`.
        location: String,
        /// The underlying error.
        #[source]
        source: sqlx::migrate::MigrateError,
    },
    /// A query failed.
    #[error("station database error while {action}")]
    Query {
        /// What was being done, e.g. "inserting measurements of run 12".
        action: String,
        /// The underlying error.
        #[source]
        source: sqlx::Error,
    },
    /// A run was begun for a device that was never upserted.
    #[error("no device with serial {serial} in the station database (upsert_device comes first)")]
    UnknownDevice {
        /// The serial asked for.
        serial: SerialNumber,
    },
    /// A user name that is already taken.
    #[error("a user named {name} already exists in the station database")]
    UserExists {
        /// The name asked for.
        name: String,
    },
    /// A run id that does not exist.
    #[error("no run with id {run_id} in the station database")]
    UnknownRun {
        /// The run id asked for.
        run_id: i64,
    },
    /// A write to a run that is no longer running.
    #[error("run {run_id} is already {status}: {action} refused")]
    RunNotRunning {
        /// The run.
        run_id: i64,
        /// Its status.
        status: RunStatus,
        /// What was refused, e.g. "finishing it".
        action: &'static str,
    },
    /// A record that cannot be stored as given.
    #[error("invalid {what}: {problem}")]
    InvalidRecord {
        /// Which record, e.g. "measurement 'offset' of run 3".
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A stored row that does not decode into the model.
    #[error("corrupt {what} in the station database: {problem}")]
    Corrupt {
        /// Which row, e.g. "serial of run 3".
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A device whose serial differs from a stored one only in case (serial identity is
    /// ASCII case-insensitive).
    #[error(
        "the block reports serial {serial} but the station database already has {stored}: serials that differ only in case are the same device"
    )]
    SerialCaseConflict {
        /// The serial as the block reports it.
        serial: SerialNumber,
        /// The serial as stored.
        stored: SerialNumber,
    },
}

impl StorageError {
    /// Whether the database was too busy to answer in time (no free connection, or a lock
    /// held past the busy timeout): worth a retry later, not a fault.
    pub fn is_busy(&self) -> bool {
        match self {
            Self::Query { source, .. } | Self::Open { source, .. } => match source {
                sqlx::Error::PoolTimedOut => true,
                sqlx::Error::Database(e) => {
                    // SQLITE_BUSY (5) and SQLITE_LOCKED (6), with their extended codes.
                    e.code()
                        .and_then(|c| c.parse::<i32>().ok())
                        .is_some_and(|c| matches!(c & 0xff, 5 | 6))
                }
                _ => false,
            },
            _ => false,
        }
    }

    /// A [`StorageError::Query`] for `action`.
    pub(crate) fn query(action: impl Into<String>, source: sqlx::Error) -> Self {
        Self::Query {
            action: action.into(),
            source,
        }
    }
}
