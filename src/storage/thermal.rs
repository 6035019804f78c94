//! Thermal sets (migration `20261219100000_thermal_sets.sql`): written when a `thermal` run
//! passes, in the transaction that ends it ([`super::Store::finish_run`]), and read per
//! device (current, history) or per run.

use serde::{Deserialize, Serialize};
use sqlx::{Sqlite, SqliteConnection, Transaction};
use strapcal_drivers::SerialNumber;

use super::thermal_model::ThermalSetView;
use super::{StorageError, Store};

/// A stored thermal set: the model and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThermalSetRecord {
    /// The run that produced it.
    pub run_id: i64,
    /// When that run ended (RFC 3339 UTC).
    pub calibrated_at: String,
    /// The set.
    #[serde(flatten)]
    pub set: ThermalSetView,
}

#[derive(sqlx::FromRow)]
struct ThermalRow {
    id: i64,
    run_id: i64,
    calibrated_at: Option<String>,
    model: String,
}

impl ThermalRow {
    fn into_record(self) -> Result<ThermalSetRecord, StorageError> {
        let id = self.id;
        Ok(ThermalSetRecord {
            run_id: self.run_id,
            calibrated_at: self.calibrated_at.ok_or_else(|| StorageError::Corrupt {
                what: format!("thermal set {id}"),
                problem: format!("its run {} has no end time", self.run_id),
            })?,
            set: serde_json::from_str(&self.model).map_err(|e| StorageError::Corrupt {
                what: format!("model of thermal set {id}"),
                problem: e.to_string(),
            })?,
        })
    }
}

const SELECT: &str = "SELECT t.id, t.run_id, r.ended_at AS calibrated_at, t.model
    FROM thermal_sets t JOIN runs r ON r.id = t.run_id";

/// Checks a set before anything is written, naming the run.
pub(super) fn check_thermal_set(run_id: i64, set: &ThermalSetView) -> Result<(), StorageError> {
    set.check().map_err(|problem| StorageError::InvalidRecord {
        what: format!("thermal set of run {run_id}"),
        problem,
    })
}

/// Inserts the thermal set of `run_id` and makes it the current one of `serial`.
pub(super) async fn insert_thermal_set(
    tx: &mut Transaction<'static, Sqlite>,
    run_id: i64,
    serial: &str,
    set: &ThermalSetView,
    now: &str,
) -> Result<i64, StorageError> {
    let action = || format!("storing the thermal set of run {run_id}");
    let model = serde_json::to_string(set).map_err(|e| StorageError::InvalidRecord {
        what: format!("thermal set of run {run_id}"),
        problem: e.to_string(),
    })?;
    let set_id = sqlx::query_scalar::<_, i64>(
        "INSERT INTO thermal_sets (run_id, serial, created_at, t_min_c, t_max_c, model)
         VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(run_id)
    .bind(serial)
    .bind(now)
    .bind(set.range_c[0])
    .bind(set.range_c[1])
    .bind(model)
    .fetch_one(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    sqlx::query(
        "INSERT INTO current_thermal_sets (serial, set_id) VALUES (?, ?)
         ON CONFLICT (serial) DO UPDATE SET set_id = excluded.set_id",
    )
    .bind(serial)
    .bind(set_id)
    .execute(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    Ok(set_id)
}

/// The current thermal set of `serial`, on an open connection.
pub(super) async fn current_thermal(
    conn: &mut SqliteConnection,
    serial: &SerialNumber,
) -> Result<Option<ThermalSetRecord>, StorageError> {
    let row: Option<ThermalRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
        "{SELECT} JOIN current_thermal_sets c ON c.set_id = t.id WHERE c.serial = ?"
    )))
    .bind(serial.as_str())
    .fetch_optional(&mut *conn)
    .await
    .map_err(|e| StorageError::query(format!("reading the thermal set of {serial}"), e))?;
    row.map(ThermalRow::into_record).transpose()
}

impl Store {
    /// The current thermal set of `serial` (`None`: it has none).
    pub async fn current_thermal_set(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<ThermalSetRecord>, StorageError> {
        let mut conn =
            self.reader.acquire().await.map_err(|e| {
                StorageError::query(format!("reading the thermal set of {serial}"), e)
            })?;
        current_thermal(&mut conn, serial).await
    }

    /// The thermal set run `run_id` produced (`None`: none, or no such run).
    pub async fn run_thermal_set(
        &self,
        run_id: i64,
    ) -> Result<Option<ThermalSetRecord>, StorageError> {
        let row: Option<ThermalRow> =
            sqlx::query_as(sqlx::AssertSqlSafe(format!("{SELECT} WHERE t.run_id = ?")))
                .bind(run_id)
                .fetch_optional(&self.reader)
                .await
                .map_err(|e| {
                    StorageError::query(format!("reading the thermal set of run {run_id}"), e)
                })?;
        row.map(ThermalRow::into_record).transpose()
    }

    /// Every thermal set of `serial`, newest first.
    pub async fn thermal_history(
        &self,
        serial: &SerialNumber,
    ) -> Result<Vec<ThermalSetRecord>, StorageError> {
        let rows: Vec<ThermalRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SELECT} WHERE t.serial = ? ORDER BY t.id DESC"
        )))
        .bind(serial.as_str())
        .fetch_all(&self.reader)
        .await
        .map_err(|e| StorageError::query(format!("reading the thermal sets of {serial}"), e))?;
        rows.into_iter().map(ThermalRow::into_record).collect()
    }
}
