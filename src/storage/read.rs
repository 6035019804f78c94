//! Reads: current coefficients, run history and detail, and the device list.

use serde::de::DeserializeOwned;
use sqlx::SqliteConnection;
use strapcal_drivers::SerialNumber;

use super::{
    AccelerometerEstimateView, ChannelCoefficientRecord, CoefficientsView, GyroEstimateView,
    MeasurementRecord, NvmState, RunDetail, RunStatus, RunSummary, SensorSetView, StorageError,
    Store, StoredEvent,
};

/// The accelerometer and gyro sets of a device or a run.
pub type SensorSetPair = (
    Option<SensorSetView<AccelerometerEstimateView>>,
    Option<SensorSetView<GyroEstimateView>>,
);

/// Kind of the coefficient set served as a device's "current coefficients".
pub(super) const CHANNEL_KIND: &str = "channel";

/// Columns of [`SummaryRow`], selected from `runs r` left-joined with `coefficient_sets cs`.
pub(super) const SUMMARY_SELECT: &str = "
    SELECT r.id, r.serial, r.procedure, r.status, r.reason, r.started_at, r.ended_at,
           r.station_id, r.operator, r.software_version, r.reference_instrument,
           r.reference_certificate, r.reference_value_v, r.reference_u_v, r.board, r.nvm_state,
           cs.id AS coefficient_set_id,
           EXISTS (SELECT 1 FROM current_coefficients cc WHERE cc.set_id = cs.id) AS is_current,
           (SELECT COUNT(*) FROM measurements m WHERE m.run_id = r.id) AS measurements,
           (SELECT COUNT(*) FROM measurements m WHERE m.run_id = r.id AND m.verdict = 'fail')
               AS failed_measurements,
           (SELECT json_group_array(kind) FROM
               (SELECT ss.kind FROM sensor_sets ss WHERE ss.run_id = r.id ORDER BY ss.kind))
               AS sensor_sets
    FROM runs r LEFT JOIN coefficient_sets cs ON cs.run_id = r.id";

#[derive(sqlx::FromRow)]
pub(super) struct SummaryRow {
    id: i64,
    serial: String,
    procedure: String,
    status: RunStatus,
    reason: Option<String>,
    started_at: String,
    ended_at: Option<String>,
    station_id: String,
    operator: String,
    software_version: String,
    reference_instrument: String,
    reference_certificate: String,
    reference_value_v: f64,
    reference_u_v: f64,
    board: String,
    nvm_state: Option<NvmState>,
    coefficient_set_id: Option<i64>,
    is_current: bool,
    measurements: i64,
    failed_measurements: i64,
    sensor_sets: String,
}

impl SummaryRow {
    pub(super) fn into_summary(self) -> Result<RunSummary, StorageError> {
        let id = self.id;
        Ok(RunSummary {
            id,
            serial: stored_serial(&self.serial, || format!("serial of run {id}"))?,
            procedure: self.procedure,
            status: self.status,
            reason: self.reason,
            started_at: self.started_at,
            ended_at: self.ended_at,
            station_id: self.station_id,
            operator: self.operator,
            software_version: self.software_version,
            reference_instrument: self.reference_instrument,
            reference_certificate: self.reference_certificate,
            reference_value_v: self.reference_value_v,
            reference_u_v: self.reference_u_v,
            board: self.board,
            coefficient_set_id: self.coefficient_set_id,
            is_current: self.is_current,
            sensor_sets: serde_json::from_str(&self.sensor_sets).map_err(|e| {
                StorageError::Corrupt {
                    what: format!("sensor set kinds of run {id}"),
                    problem: e.to_string(),
                }
            })?,
            measurements: self.measurements,
            failed_measurements: self.failed_measurements,
            nvm_state: self.nvm_state,
        })
    }
}

#[derive(sqlx::FromRow)]
struct SetRow {
    set_id: i64,
    serial: String,
    run_id: i64,
    calibrated_at: Option<String>,
}

#[derive(sqlx::FromRow)]
struct SensorRow {
    set_id: i64,
    kind: String,
    run_id: i64,
    calibrated_at: Option<String>,
    estimate: String,
    channel_set_id: Option<i64>,
    channel_run_id: Option<i64>,
    current_channel_set_id: Option<i64>,
}

impl SensorRow {
    fn into_view<T: DeserializeOwned>(self) -> Result<SensorSetView<T>, StorageError> {
        let set_id = self.set_id;
        Ok(SensorSetView {
            run_id: self.run_id,
            channel_set_id: self.channel_set_id,
            channel_run_id: self.channel_run_id,
            stale: self.current_channel_set_id != self.channel_set_id,
            calibrated_at: self.calibrated_at.ok_or_else(|| StorageError::Corrupt {
                what: format!("{} set {set_id}", self.kind),
                problem: format!("its run {} has no end time", self.run_id),
            })?,
            estimate: serde_json::from_str(&self.estimate).map_err(|e| StorageError::Corrupt {
                what: format!("estimate of {} set {set_id}", self.kind),
                problem: e.to_string(),
            })?,
        })
    }
}

/// Columns of [`SensorRow`], selected from `sensor_sets s` joined with `runs r`, the channel
/// set it was fitted against (`fit`, `fcs`) and the device's current channel set.
const SENSOR_SELECT: &str = "
    SELECT s.id AS set_id, s.kind, s.run_id, r.ended_at AS calibrated_at, s.estimate,
           fit.channel_set_id, fcs.run_id AS channel_run_id,
           (SELECT cc.set_id FROM current_coefficients cc
            WHERE cc.serial = s.serial AND cc.kind = 'channel') AS current_channel_set_id
    FROM sensor_sets s JOIN runs r ON r.id = s.run_id
    LEFT JOIN sensor_set_channel_sets fit ON fit.set_id = s.id
    LEFT JOIN coefficient_sets fcs ON fcs.id = fit.channel_set_id";

impl Store {
    /// The current coefficients of `serial`: its channel set and its accelerometer and gyro
    /// sets. `None` if it has none of them (see [`CoefficientsView`] for `run_id` without a
    /// channel set).
    pub async fn current_coefficients(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<CoefficientsView>, StorageError> {
        let action = || format!("reading current coefficients of {serial}");
        let mut tx = self
            .reader
            .begin()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let row: Option<SetRow> = sqlx::query_as(
            "SELECT cs.id AS set_id, cs.serial, cs.run_id, r.ended_at AS calibrated_at
             FROM current_coefficients cc
             JOIN coefficient_sets cs ON cs.id = cc.set_id
             JOIN runs r ON r.id = cs.run_id
             WHERE cc.serial = ? AND cc.kind = ?",
        )
        .bind(serial.as_str())
        .bind(CHANNEL_KIND)
        .fetch_optional(&mut *tx)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let sensors = current_sensor_rows(&mut tx, serial).await?;
        let view = match row {
            Some(row) => Some(channel_view(&mut tx, row).await?),
            None => None,
        };
        let nvm = super::nvm::nvm_view(&mut tx, serial).await?;
        let thermal = super::thermal::current_thermal(&mut tx, serial).await?;
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        // After the transaction: an in-memory store has a single connection.
        let model = self.latest_model_write(serial).await?;
        let acceptance = self.latest_acceptance(serial).await?;
        let view = match (combine(serial, view, sensors)?, thermal) {
            (Some(view), thermal) => Some(CoefficientsView { thermal, ..view }),
            (None, Some(thermal)) => Some(CoefficientsView {
                serial: serial.clone(),
                run_id: thermal.run_id,
                calibrated_at: thermal.calibrated_at.clone(),
                channels: Vec::new(),
                accelerometer: None,
                gyro: None,
                thermal: Some(thermal),
                nvm: None,
                model: None,
                acceptance: None,
            }),
            (None, None) => None,
        };
        Ok(view.map(|view| CoefficientsView {
            nvm,
            model,
            acceptance,
            ..view
        }))
    }

    /// The current accelerometer and gyro sets of `serial` (each `None` if it has none).
    pub async fn current_sensor_sets(
        &self,
        serial: &SerialNumber,
    ) -> Result<SensorSetPair, StorageError> {
        let mut conn = self.reader.acquire().await.map_err(|e| {
            StorageError::query(format!("reading current sensor sets of {serial}"), e)
        })?;
        sensor_pair(current_sensor_rows(&mut conn, serial).await?)
    }

    /// The accelerometer and gyro sets run `run_id` produced (each `None` if it produced none;
    /// both `None` for an unknown run).
    pub async fn run_sensor_sets(&self, run_id: i64) -> Result<SensorSetPair, StorageError> {
        let mut conn = self.reader.acquire().await.map_err(|e| {
            StorageError::query(format!("reading the sensor sets of run {run_id}"), e)
        })?;
        sensor_pair(run_sensor_rows(&mut conn, run_id).await?)
    }

    /// Every run of `serial`, newest first (empty for an unknown serial).
    pub async fn history(&self, serial: &SerialNumber) -> Result<Vec<RunSummary>, StorageError> {
        let rows: Vec<SummaryRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SUMMARY_SELECT} WHERE r.serial = ? ORDER BY r.started_at DESC, r.id DESC"
        )))
        .bind(serial.as_str())
        .fetch_all(&self.reader)
        .await
        .map_err(|e| StorageError::query(format!("reading the run history of {serial}"), e))?;
        rows.into_iter().map(SummaryRow::into_summary).collect()
    }

    /// Everything recorded about run `run_id`, if it exists.
    pub async fn run_detail(&self, run_id: i64) -> Result<Option<RunDetail>, StorageError> {
        let action = || format!("reading run {run_id}");
        let mut conn = self
            .reader
            .begin()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let row: Option<SummaryRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SUMMARY_SELECT} WHERE r.id = ?"
        )))
        .bind(run_id)
        .fetch_optional(&mut *conn)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let Some(row) = row else {
            return Ok(None);
        };
        let config_toml: String = sqlx::query_scalar("SELECT config_toml FROM runs WHERE id = ?")
            .bind(run_id)
            .fetch_one(&mut *conn)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let measurements: Vec<MeasurementRecord> = sqlx::query_as(
            "SELECT step, channel, name, value, unit, u, lower_limit, upper_limit, verdict
             FROM measurements WHERE run_id = ? ORDER BY id",
        )
        .bind(run_id)
        .fetch_all(&mut *conn)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let events: Vec<StoredEvent> = sqlx::query_as(
            "SELECT at, step, channel, kind, message FROM run_events WHERE run_id = ? ORDER BY id",
        )
        .bind(run_id)
        .fetch_all(&mut *conn)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let set: Option<SetRow> = sqlx::query_as(
            "SELECT cs.id AS set_id, cs.serial, cs.run_id, r.ended_at AS calibrated_at
             FROM coefficient_sets cs JOIN runs r ON r.id = cs.run_id
             WHERE cs.run_id = ?",
        )
        .bind(run_id)
        .fetch_optional(&mut *conn)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let coefficients = match set {
            Some(set) => Some(channel_view(&mut conn, set).await?),
            None => None,
        };
        let (accelerometer, gyro) = sensor_pair(run_sensor_rows(&mut conn, run_id).await?)?;
        conn.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let coefficients = coefficients.map(|view| CoefficientsView {
            accelerometer: accelerometer.clone(),
            gyro: gyro.clone(),
            ..view
        });
        Ok(Some(RunDetail {
            run: row.into_summary()?,
            config_toml,
            measurements,
            events,
            coefficients,
            accelerometer,
            gyro,
        }))
    }

    /// Whether `serial` was ever upserted.
    pub async fn device_exists(&self, serial: &SerialNumber) -> Result<bool, StorageError> {
        sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM devices WHERE serial = ?)")
            .bind(serial.as_str())
            .fetch_one(&self.reader)
            .await
            .map_err(|e| StorageError::query(format!("looking up device {serial}"), e))
    }
}

/// The channel set `set` with its coefficients (no sensor sets yet).
async fn channel_view(
    conn: &mut SqliteConnection,
    set: SetRow,
) -> Result<CoefficientsView, StorageError> {
    let set_id = set.set_id;
    let channels: Vec<ChannelCoefficientRecord> = sqlx::query_as(
        "SELECT o.channel_index AS \"index\", o.channel_name AS name,
                o.value AS offset_v, o.u AS offset_u_v, g.value AS gain, g.u AS gain_u
         FROM coefficients o
         JOIN coefficients g ON g.set_id = o.set_id AND g.channel_index = o.channel_index
                            AND g.coefficient = 'gain'
         WHERE o.set_id = ? AND o.coefficient = 'offset'
         ORDER BY o.channel_index",
    )
    .bind(set_id)
    .fetch_all(&mut *conn)
    .await
    .map_err(|e| StorageError::query(format!("reading coefficient set {set_id}"), e))?;
    Ok(CoefficientsView {
        serial: stored_serial(&set.serial, || {
            format!("serial of coefficient set {set_id}")
        })?,
        run_id: set.run_id,
        calibrated_at: set.calibrated_at.ok_or_else(|| StorageError::Corrupt {
            what: format!("coefficient set {set_id}"),
            problem: format!("its run {} has no end time", set.run_id),
        })?,
        channels,
        accelerometer: None,
        gyro: None,
        thermal: None,
        nvm: None,
        model: None,
        acceptance: None,
    })
}

/// The current sensor sets of `serial`, as stored.
async fn current_sensor_rows(
    conn: &mut SqliteConnection,
    serial: &SerialNumber,
) -> Result<Vec<SensorRow>, StorageError> {
    sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SENSOR_SELECT} JOIN current_sensor_sets c ON c.set_id = s.id
         WHERE c.serial = ? ORDER BY s.kind"
    )))
    .bind(serial.as_str())
    .fetch_all(&mut *conn)
    .await
    .map_err(|e| StorageError::query(format!("reading current sensor sets of {serial}"), e))
}

/// The sensor sets run `run_id` produced, as stored.
async fn run_sensor_rows(
    conn: &mut SqliteConnection,
    run_id: i64,
) -> Result<Vec<SensorRow>, StorageError> {
    sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SENSOR_SELECT} WHERE s.run_id = ? ORDER BY s.kind"
    )))
    .bind(run_id)
    .fetch_all(&mut *conn)
    .await
    .map_err(|e| StorageError::query(format!("reading the sensor sets of run {run_id}"), e))
}

/// Decodes at most one accelerometer and one gyro row.
fn sensor_pair(rows: Vec<SensorRow>) -> Result<SensorSetPair, StorageError> {
    let (mut accelerometer, mut gyro) = (None, None);
    for row in rows {
        match row.kind.as_str() {
            "accelerometer" => accelerometer = Some(row.into_view()?),
            "gyro" => gyro = Some(row.into_view()?),
            other => {
                return Err(StorageError::Corrupt {
                    what: format!("sensor set {}", row.set_id),
                    problem: format!("unknown kind {other:?}"),
                });
            }
        }
    }
    Ok((accelerometer, gyro))
}

/// The current coefficients from the channel set (if any) and the current sensor rows; `run_id`
/// and `calibrated_at` fall back to the newest sensor set's.
fn combine(
    serial: &SerialNumber,
    channel: Option<CoefficientsView>,
    sensors: Vec<SensorRow>,
) -> Result<Option<CoefficientsView>, StorageError> {
    let newest = sensors
        .iter()
        .max_by(|a, b| {
            (a.calibrated_at.as_deref(), a.run_id).cmp(&(b.calibrated_at.as_deref(), b.run_id))
        })
        .map(|row| (row.run_id, row.calibrated_at.clone()));
    let (accelerometer, gyro) = sensor_pair(sensors)?;
    let view = match (channel, newest) {
        (Some(view), _) => view,
        (None, Some((run_id, calibrated_at))) => CoefficientsView {
            serial: serial.clone(),
            run_id,
            calibrated_at: calibrated_at.ok_or_else(|| StorageError::Corrupt {
                what: format!("sensor sets of {serial}"),
                problem: format!("run {run_id} has no end time"),
            })?,
            channels: Vec::new(),
            accelerometer: None,
            gyro: None,
            thermal: None,
            nvm: None,
            model: None,
            acceptance: None,
        },
        (None, None) => return Ok(None),
    };
    Ok(Some(CoefficientsView {
        accelerometer,
        gyro,
        ..view
    }))
}

/// Parses a serial as stored; the API only stores valid ones, so failure means corruption.
pub(super) fn stored_serial(
    text: &str,
    what: impl Fn() -> String,
) -> Result<SerialNumber, StorageError> {
    SerialNumber::parse(text).map_err(|e| StorageError::Corrupt {
        what: what(),
        problem: e.to_string(),
    })
}
