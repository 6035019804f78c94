//! The database audit after a part: SQLite's own checks and the station's invariants.
//!
//! Reads the station's SQLite file through its own read-only connection: `PRAGMA
//! integrity_check`, `PRAGMA foreign_key_check`, runs per status, and every coefficient or
//! sensor set that is current (or exists at all) although its run did not pass.

use std::path::Path;

use anyhow::Context;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePool, SqlitePoolOptions};

use super::PartReport;

/// What the audit found.
#[derive(Debug, Clone, Default)]
pub struct Audit {
    /// `PRAGMA integrity_check` rows, joined (`ok` when sound).
    pub integrity: String,
    /// Rows of `PRAGMA foreign_key_check` (dangling references).
    pub foreign_key_violations: usize,
    /// Runs per status, by status name.
    pub runs_by_status: Vec<(String, i64)>,
    /// Current sets (channel, accelerometer, gyro) whose run is not `passed`, described.
    pub current_from_unpassed: Vec<String>,
    /// Sets of any kind attached to a run that is not `passed`.
    pub sets_from_unpassed: i64,
}

impl Audit {
    /// The counts as `passed 3, aborted 7`.
    pub fn status_summary(&self) -> String {
        let parts: Vec<String> = self
            .runs_by_status
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect();
        parts.join(", ")
    }

    /// Adds the audit's figures and its four checks to `report`.
    pub fn report_into(&self, report: &mut PartReport) {
        report.figure("runs by status", self.status_summary());
        report.check(
            "PRAGMA integrity_check",
            self.integrity == "ok",
            &self.integrity,
        );
        report.check(
            "PRAGMA foreign_key_check",
            self.foreign_key_violations == 0,
            format!("{} violations", self.foreign_key_violations),
        );
        let current = &self.current_from_unpassed;
        report.check(
            "current sets from runs that did not pass",
            current.is_empty(),
            if current.is_empty() {
                "0".to_owned()
            } else {
                format!("{}: {}", current.len(), current.join("; "))
            },
        );
        report.check(
            "sets attached to runs that did not pass",
            self.sets_from_unpassed == 0,
            self.sets_from_unpassed.to_string(),
        );
    }
}

/// A read-only connection to the station database at `path`.
pub async fn connect(path: &Path) -> anyhow::Result<SqlitePool> {
    let options = SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .busy_timeout(std::time::Duration::from_secs(5));
    SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .with_context(|| format!("opening {} for the audit", path.display()))
}

/// Current sets whose run is not `passed`, one description per row.
const CURRENT_FROM_UNPASSED: &str = "
SELECT 'channel set ' || s.id || ' of ' || c.serial || ' from run ' || r.id || ' (' || r.status || ')'
FROM current_coefficients c
JOIN coefficient_sets s ON s.id = c.set_id
JOIN runs r ON r.id = s.run_id
WHERE r.status <> 'passed'
UNION ALL
SELECT c.kind || ' set ' || s.id || ' of ' || c.serial || ' from run ' || r.id || ' (' || r.status || ')'
FROM current_sensor_sets c
JOIN sensor_sets s ON s.id = c.set_id
JOIN runs r ON r.id = s.run_id
WHERE r.status <> 'passed'";

/// Sets (current or not) attached to a run that is not `passed`.
const SETS_FROM_UNPASSED: &str = "
SELECT (SELECT COUNT(*) FROM coefficient_sets s JOIN runs r ON r.id = s.run_id WHERE r.status <> 'passed')
     + (SELECT COUNT(*) FROM sensor_sets s JOIN runs r ON r.id = s.run_id WHERE r.status <> 'passed')";

/// Audits the station database at `path`.
pub async fn audit(path: &Path) -> anyhow::Result<Audit> {
    let pool = connect(path).await?;
    let integrity: Vec<(String,)> = sqlx::query_as("PRAGMA integrity_check")
        .fetch_all(&pool)
        .await
        .context("PRAGMA integrity_check")?;
    let foreign: Vec<sqlx::sqlite::SqliteRow> = sqlx::query("PRAGMA foreign_key_check")
        .fetch_all(&pool)
        .await
        .context("PRAGMA foreign_key_check")?;
    let runs_by_status: Vec<(String, i64)> =
        sqlx::query_as("SELECT status, COUNT(*) FROM runs GROUP BY status ORDER BY status")
            .fetch_all(&pool)
            .await
            .context("counting runs per status")?;
    let current: Vec<(String,)> = sqlx::query_as(CURRENT_FROM_UNPASSED)
        .fetch_all(&pool)
        .await
        .context("joining current sets to their runs")?;
    let (sets_from_unpassed,): (i64,) = sqlx::query_as(SETS_FROM_UNPASSED)
        .fetch_one(&pool)
        .await
        .context("counting sets of runs that did not pass")?;
    pool.close().await;
    Ok(Audit {
        integrity: integrity
            .into_iter()
            .map(|(row,)| row)
            .collect::<Vec<_>>()
            .join("; "),
        foreign_key_violations: foreign.len(),
        runs_by_status,
        current_from_unpassed: current.into_iter().map(|(row,)| row).collect(),
        sets_from_unpassed,
    })
}

/// The status and reason of run `run_id`, if it exists.
pub async fn run_status(
    pool: &SqlitePool,
    run_id: i64,
) -> anyhow::Result<Option<(String, Option<String>)>> {
    sqlx::query_as("SELECT status, reason FROM runs WHERE id = ?")
        .bind(run_id)
        .fetch_optional(pool)
        .await
        .with_context(|| format!("reading run {run_id}"))
}
