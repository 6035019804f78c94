//! The device's latest acceptance verdict (procedure `acceptance`, docs/acceptance.md), as
//! served: `accepted` with the reasons, from the run that produced it.

use serde::{Deserialize, Serialize};
use strapcal_drivers::SerialNumber;

use super::{StorageError, Store};

/// The latest finished acceptance run of a device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcceptanceView {
    /// The run.
    pub run_id: i64,
    /// When it ended (RFC 3339 UTC).
    pub tested_at: String,
    /// Whether the compensated block met `[acceptance]` and its model was the current one.
    pub accepted: bool,
    /// Why not (empty when accepted): each failed or marginal check, a stale or corrupted
    /// model, or why the run could not complete.
    pub reasons: Vec<String>,
}

#[derive(sqlx::FromRow)]
struct Row {
    id: i64,
    status: String,
    reason: Option<String>,
    ended_at: Option<String>,
}

impl Store {
    /// The latest finished acceptance run of `serial` (`None`: never tested).
    pub async fn latest_acceptance(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<AcceptanceView>, StorageError> {
        let row: Option<Row> = sqlx::query_as(
            "SELECT id, status, reason, ended_at FROM runs
             WHERE serial = ? AND procedure = 'acceptance' AND status <> 'running'
             ORDER BY id DESC LIMIT 1",
        )
        .bind(serial.as_str())
        .fetch_optional(&self.reader)
        .await
        .map_err(|e| StorageError::query(format!("reading the acceptance of {serial}"), e))?;
        Ok(row.map(|r| {
            let accepted = r.status == "passed";
            let reasons = match (accepted, r.reason) {
                (true, _) => Vec::new(),
                (false, Some(reason)) => match reason.strip_prefix("not accepted: ") {
                    Some(list) => list.split("; ").map(str::to_owned).collect(),
                    None => vec![reason],
                },
                (false, None) => vec![format!("the run ended {}", r.status)],
            };
            AcceptanceView {
                run_id: r.id,
                tested_at: r.ended_at.unwrap_or_default(),
                accepted,
                reasons,
            }
        }))
    }
}
