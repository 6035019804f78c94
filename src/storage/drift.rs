//! Reads for the device page's coefficient drift plots: one coefficient's value and standard
//! uncertainty across a device's calibrations, newest first, at most a given number of
//! calibrations (each query walks the device's runs through `runs_by_serial` and stops at the
//! limit), and the size of a run's recorded segments for the run page's downloads.

use strapcal_drivers::SerialNumber;

use super::{StorageError, Store};

/// Most calibrations a drift read returns when asked for more.
pub const MAX_DRIFT_POINTS: usize = 100;

/// One calibration's value of a coefficient.
#[derive(Debug, Clone, PartialEq, serde::Serialize, sqlx::FromRow)]
pub struct DriftPoint {
    /// The run that produced the set.
    pub run_id: i64,
    /// When that run ended (RFC 3339 UTC).
    pub calibrated_at: String,
    /// The coefficient, in its stored unit (SI; volts for an offset, 1 for a gain).
    pub value: f64,
    /// Its standard uncertainty (k = 1), same unit.
    pub u: f64,
}

/// Which stored coefficient a drift read follows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DriftCoefficient {
    /// `offset` or `gain` of the channel named `channel` in the channel sets.
    Channel {
        /// `"offset"` or `"gain"`.
        coefficient: String,
        /// The channel's name, e.g. `ax`.
        channel: String,
    },
    /// Parameter `name` (e.g. `b_x`, `S_xy`) of the `kind` sets (`accelerometer`, `gyro`).
    Sensor {
        /// `"accelerometer"` or `"gyro"`.
        kind: String,
        /// The parameter's name in `sensor_parameters`.
        name: String,
    },
}

impl Store {
    /// Coefficient `which` of `serial`'s most recent `limit` calibrations that have it
    /// (`limit` at most [`MAX_DRIFT_POINTS`]), oldest first. Empty for an unknown serial or
    /// coefficient.
    pub async fn coefficient_drift(
        &self,
        serial: &SerialNumber,
        which: &DriftCoefficient,
        limit: usize,
    ) -> Result<Vec<DriftPoint>, StorageError> {
        let limit = limit.min(MAX_DRIFT_POINTS) as i64;
        let action = || format!("reading the drift of {which:?} of {serial}");
        let mut points: Vec<DriftPoint> = match which {
            DriftCoefficient::Channel {
                coefficient,
                channel,
            } => {
                sqlx::query_as::<_, DriftPoint>(
                    "SELECT r.id AS run_id, r.ended_at AS calibrated_at, c.value, c.u
                     FROM runs r
                     JOIN coefficient_sets cs ON cs.run_id = r.id AND cs.kind = 'channel'
                     JOIN coefficients c ON c.set_id = cs.id AND c.coefficient = ?
                                        AND c.channel_name = ?
                     WHERE r.serial = ? AND r.ended_at IS NOT NULL
                     ORDER BY r.started_at DESC, r.id DESC LIMIT ?",
                )
                .bind(coefficient)
                .bind(channel)
                .bind(serial.as_str())
                .bind(limit)
                .fetch_all(&self.reader)
                .await
            }
            DriftCoefficient::Sensor { kind, name } => {
                sqlx::query_as::<_, DriftPoint>(
                    "SELECT r.id AS run_id, r.ended_at AS calibrated_at, p.value, p.u
                     FROM runs r
                     JOIN sensor_sets s ON s.run_id = r.id AND s.kind = ?
                     JOIN sensor_parameters p ON p.set_id = s.id AND p.name = ?
                     WHERE r.serial = ? AND r.ended_at IS NOT NULL
                     ORDER BY r.started_at DESC, r.id DESC LIMIT ?",
                )
                .bind(kind)
                .bind(name)
                .bind(serial.as_str())
                .bind(limit)
                .fetch_all(&self.reader)
                .await
            }
        }
        .map_err(|e| StorageError::query(action(), e))?;
        points.reverse();
        Ok(points)
    }

    /// The number of recorded sensor segments of run `run_id` and their samples in all
    /// (`(0, 0)` if it has none).
    pub async fn sensor_segment_totals(&self, run_id: i64) -> Result<(i64, i64), StorageError> {
        sqlx::query_as::<_, (i64, i64)>(
            "SELECT COUNT(*), COALESCE(SUM(samples), 0) FROM sensor_segments WHERE run_id = ?",
        )
        .bind(run_id)
        .fetch_one(&self.reader)
        .await
        .map_err(|e| StorageError::query(format!("counting the segments of run {run_id}"), e))
    }
}
