//! The device list and the overview: keyset pages of devices with a serial-prefix search,
//! one device by serial, the station's most recent runs and its status counts.
//!
//! Every query here does work bounded by the page size, not by the number of devices: the
//! list walks the index `devices_by_serial_nocase`, the recent runs walk `runs_by_start`,
//! and the counts are one row of `station_counts` (kept by triggers). The query-plan test
//! (`tests/station/query_plans.rs`) holds every one of them to it.
//!
//! Serial identity is ASCII case-insensitive (see the migration `…_http_indexes.sql`): the
//! list is ordered by the case-folded serial, a prefix search ignores case, and
//! [`Store::device`] finds `SB-001` when asked for `sb-001`, answering with the spelling the
//! block reported.

use serde::{Deserialize, Serialize};
use strapcal_drivers::SerialNumber;

use super::read::{CHANNEL_KIND, SUMMARY_SELECT, SummaryRow, stored_serial};
use super::{DeviceSummary, NvmView, RunStatus, RunSummary, StorageError, Store};

/// One page of the device list.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DeviceQuery {
    /// Only serials that start with this, ignoring ASCII case (`None`: all).
    pub prefix: Option<String>,
    /// Only serials after this one in the list's order (the previous page's `next`).
    pub after: Option<String>,
    /// At most this many devices (at least 1).
    pub limit: usize,
}

/// A page of devices and the cursor of the next one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DevicePage {
    /// The devices, ordered by serial ignoring ASCII case.
    pub devices: Vec<DeviceSummary>,
    /// Pass as `after` for the next page; `None` on the last page.
    pub next: Option<String>,
}

/// What the station's overview shows of its state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StationStatus {
    /// Devices known.
    pub devices: i64,
    /// Runs stored, of every status.
    pub runs: i64,
    /// Runs running now.
    pub running: i64,
}

/// Columns of [`DeviceRow`], selected from `devices d`; each sub-select is one index lookup.
const DEVICE_SELECT: &str = "
    SELECT d.serial, d.firmware_version, d.first_seen,
           latest.started_at AS last_run_at, latest.status AS last_status,
           COALESCE(
               (SELECT cs.run_id FROM current_coefficients cc
                JOIN coefficient_sets cs ON cs.id = cc.set_id
                WHERE cc.serial = d.serial AND cc.kind = ?1),
               (SELECT ss.run_id FROM current_sensor_sets cur
                JOIN sensor_sets ss ON ss.id = cur.set_id
                JOIN runs sr ON sr.id = ss.run_id
                WHERE cur.serial = d.serial
                ORDER BY sr.ended_at DESC, ss.run_id DESC LIMIT 1)) AS current_run_id,
           (SELECT COUNT(*) FROM runs r WHERE r.serial = d.serial) AS runs
    FROM devices d
    LEFT JOIN runs latest ON latest.id = (
        SELECT r.id FROM runs r WHERE r.serial = d.serial
        ORDER BY r.started_at DESC, r.id DESC LIMIT 1)";

/// A page from the lower bound ?2 (inclusive) below ?3, at most ?4 rows.
const DEVICE_PAGE_FROM: &str =
    "WHERE d.serial COLLATE NOCASE >= ?2 AND d.serial COLLATE NOCASE < ?3
     ORDER BY d.serial COLLATE NOCASE LIMIT ?4";

/// A page after the cursor ?2 (exclusive) below ?3, at most ?4 rows.
const DEVICE_PAGE_AFTER: &str =
    "WHERE d.serial COLLATE NOCASE > ?2 AND d.serial COLLATE NOCASE < ?3
     ORDER BY d.serial COLLATE NOCASE LIMIT ?4";

#[derive(sqlx::FromRow)]
struct DeviceRow {
    serial: String,
    firmware_version: String,
    first_seen: String,
    last_run_at: Option<String>,
    last_status: Option<RunStatus>,
    current_run_id: Option<i64>,
    runs: i64,
}

impl Store {
    /// Every known device, ordered by serial ignoring case. Its work grows with the number
    /// of devices: for the command line and tests; the server pages with
    /// [`Store::devices_page`].
    pub async fn devices(&self) -> Result<Vec<DeviceSummary>, StorageError> {
        let rows: Vec<DeviceRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{DEVICE_SELECT} ORDER BY d.serial COLLATE NOCASE"
        )))
        .bind(CHANNEL_KIND)
        .fetch_all(&self.reader)
        .await
        .map_err(|e| StorageError::query("listing devices", e))?;
        self.summaries(rows, "listing devices").await
    }

    /// One page of the device list (`query.limit` at least 1).
    pub async fn devices_page(&self, query: &DeviceQuery) -> Result<DevicePage, StorageError> {
        let limit = query.limit.max(1);
        // Serials are ASCII below 0x7f, so [p, p + DEL) is exactly "starts with p" in the
        // case-folded order of the index (p = "" for all devices). The cursor, when past the
        // prefix's start, replaces the lower bound, so that the index range starts at the
        // page instead of being filtered up to it.
        let low = query.prefix.as_deref().unwrap_or("").to_ascii_lowercase();
        let high = format!("{low}\u{7f}");
        let after = query.after.as_deref().map(str::to_ascii_lowercase);
        let (sql, from) = match after {
            Some(after) if after >= low => (DEVICE_PAGE_AFTER, after),
            _ => (DEVICE_PAGE_FROM, low),
        };
        let mut rows: Vec<DeviceRow> =
            sqlx::query_as(sqlx::AssertSqlSafe(format!("{DEVICE_SELECT} {sql}")))
                .bind(CHANNEL_KIND)
                .bind(from)
                .bind(high)
                .bind(i64::try_from(limit + 1).unwrap_or(i64::MAX))
                .fetch_all(&self.reader)
                .await
                .map_err(|e| StorageError::query("listing a page of devices", e))?;
        let next = if rows.len() > limit {
            rows.truncate(limit);
            rows.last().map(|row| row.serial.clone())
        } else {
            None
        };
        let devices = self.summaries(rows, "listing a page of devices").await?;
        Ok(DevicePage { devices, next })
    }

    /// The device whose serial is `serial` ignoring ASCII case, if any.
    pub async fn device(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<DeviceSummary>, StorageError> {
        let action = format!("looking up device {serial}");
        let rows: Vec<DeviceRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{DEVICE_SELECT} WHERE d.serial = ?2 COLLATE NOCASE"
        )))
        .bind(CHANNEL_KIND)
        .bind(serial.as_str())
        .fetch_all(&self.reader)
        .await
        .map_err(|e| StorageError::query(action.clone(), e))?;
        Ok(self.summaries(rows, &action).await?.pop())
    }

    /// The serial as stored of the device whose serial is `serial` ignoring ASCII case.
    pub async fn stored_serial(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<SerialNumber>, StorageError> {
        let action = || format!("looking up device {serial}");
        let text: Option<String> =
            sqlx::query_scalar("SELECT serial FROM devices WHERE serial = ? COLLATE NOCASE")
                .bind(serial.as_str())
                .fetch_optional(&self.reader)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        text.map(|t| stored_serial(&t, action)).transpose()
    }

    /// The station's `limit` most recently started runs, newest first.
    pub async fn recent_runs(&self, limit: usize) -> Result<Vec<RunSummary>, StorageError> {
        let rows: Vec<SummaryRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SUMMARY_SELECT} ORDER BY r.started_at DESC, r.id DESC LIMIT ?"
        )))
        .bind(i64::try_from(limit).unwrap_or(i64::MAX))
        .fetch_all(&self.reader)
        .await
        .map_err(|e| StorageError::query("reading the most recent runs", e))?;
        rows.into_iter().map(SummaryRow::into_summary).collect()
    }

    /// The station's counts: devices, runs, runs running now.
    pub async fn station_status(&self) -> Result<StationStatus, StorageError> {
        let action = "reading the station status";
        let (devices, runs): (i64, i64) =
            sqlx::query_as("SELECT devices, runs FROM station_counts WHERE id = 1")
                .fetch_one(&self.reader)
                .await
                .map_err(|e| StorageError::query(action, e))?;
        let running: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM runs WHERE status = 'running'")
            .fetch_one(&self.reader)
            .await
            .map_err(|e| StorageError::query(action, e))?;
        Ok(StationStatus {
            devices,
            runs,
            running,
        })
    }

    /// The summaries of `rows`, with their NVM views (two queries for all of them).
    async fn summaries(
        &self,
        rows: Vec<DeviceRow>,
        action: &str,
    ) -> Result<Vec<DeviceSummary>, StorageError> {
        let mut conn = self
            .reader
            .acquire()
            .await
            .map_err(|e| StorageError::query(action, e))?;
        let serials: Vec<&str> = rows.iter().map(|row| row.serial.as_str()).collect();
        let mut nvm = super::nvm::nvm_views(&mut conn, &serials).await?;
        rows.into_iter()
            .map(|row| {
                let view = nvm.remove(&row.serial);
                summary(row, view)
            })
            .collect()
    }
}

fn summary(row: DeviceRow, nvm: Option<NvmView>) -> Result<DeviceSummary, StorageError> {
    let serial = stored_serial(&row.serial, || "serial of a device".into())?;
    Ok(DeviceSummary {
        serial,
        firmware_version: row.firmware_version,
        first_seen: row.first_seen,
        last_run_at: row.last_run_at,
        last_status: row.last_status,
        current_run_id: row.current_run_id,
        runs: row.runs,
        nvm,
    })
}
