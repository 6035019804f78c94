//! What runs left in the block's NVM (columns `runs.nvm_state` and `runs.nvm_contents` of
//! `migrations/20261216000100_nvm_state.sql`), and what the device views say about it.
//!
//! The station writes the NVM as a transaction (`station::channel_run::write_and_read_back`):
//! it records `unverified` before it sends the write, then `new` (the written set read back
//! bit for bit) or `restored` (the contents read before writing are back, read back bit for
//! bit) with the table it read back. A run that dies mid-write keeps `unverified`, which is
//! then the truth. The device views carry [`NvmView`]: the state of the latest run that
//! touched the NVM and whether the NVM holds the device's current channel set, found by
//! comparing that run's verified contents with the set, bit for bit. After a restore the NVM
//! holds what it held before the run: the current set only if the run that wrote it is the
//! one whose set is current (and no other station or tool wrote it since).

use std::collections::HashMap;

use serde::{Deserialize, Serialize};
use sqlx::SqliteConnection;
use strapcal_drivers::{ChannelCoefficients, SerialNumber};

use super::write::require_running;
use super::{StorageError, Store};

/// What a run left in the block's NVM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, sqlx::Type)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum NvmState {
    /// The run's new set is in the block, read back bit for bit.
    New,
    /// The new set did not verify; the contents read before writing are back, read back bit
    /// for bit.
    Restored,
    /// Neither could be verified (or the run died while writing): the block's NVM matches no
    /// stored set.
    Unverified,
}

impl NvmState {
    /// The state as stored and serialized: `"new"`, `"restored"` or `"unverified"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::New => "new",
            Self::Restored => "restored",
            Self::Unverified => "unverified",
        }
    }
}

impl std::fmt::Display for NvmState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A device's NVM as the station knows it, in the device views (`CoefficientsView::nvm`,
/// `DeviceSummary::nvm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NvmView {
    /// The state recorded by the latest run that touched the block's NVM.
    pub state: NvmState,
    /// That run.
    pub run_id: i64,
    /// Whether the block's NVM holds the device's current channel set (bit for bit).
    pub holds_current_set: bool,
    /// The same in words, for people.
    pub message: String,
}

#[derive(sqlx::FromRow)]
struct NvmRow {
    #[sqlx(default)]
    serial: String,
    id: i64,
    nvm_state: NvmState,
    nvm_contents: Option<String>,
}

#[derive(sqlx::FromRow)]
struct CurrentRow {
    #[sqlx(default)]
    serial: String,
    run_id: i64,
    channel_index: i64,
    offset_v: f64,
    gain: f64,
}

impl Store {
    /// Records what running run `run_id` left in the block's NVM: `contents` is the table
    /// read back (the new set for [`NvmState::New`], the previous contents for
    /// [`NvmState::Restored`]) and must be absent for [`NvmState::Unverified`].
    ///
    /// Refused: contents that do not fit the state or are not finite, a run that does not
    /// exist or is not running.
    pub async fn record_nvm(
        &self,
        run_id: i64,
        state: NvmState,
        contents: Option<&[ChannelCoefficients]>,
    ) -> Result<(), StorageError> {
        let invalid = |problem: String| StorageError::InvalidRecord {
            what: format!("NVM state {state} of run {run_id}"),
            problem,
        };
        let json = match (state, contents) {
            (NvmState::Unverified, None) => None,
            (NvmState::Unverified, Some(_)) => {
                return Err(invalid("an unverified NVM has no known contents".into()));
            }
            (_, None) => return Err(invalid("the contents read back are missing".into())),
            (_, Some(table)) => {
                if let Some(i) = table
                    .iter()
                    .position(|c| !(c.offset_v.is_finite() && c.gain.is_finite()))
                {
                    return Err(invalid(format!("channel {i} is not finite")));
                }
                Some(serde_json::to_string(table).map_err(|e| invalid(e.to_string()))?)
            }
        };
        let action = || format!("recording the NVM state of run {run_id}");
        let mut tx = self.begin_write(&action).await?;
        require_running(&mut tx, run_id, "recording its NVM state").await?;
        sqlx::query("UPDATE runs SET nvm_state = ?, nvm_contents = ? WHERE id = ?")
            .bind(state)
            .bind(json)
            .bind(run_id)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))
    }
}

/// The NVM of `serial` as the station knows it; `None` if no run ever touched it.
pub(super) async fn nvm_view(
    conn: &mut SqliteConnection,
    serial: &SerialNumber,
) -> Result<Option<NvmView>, StorageError> {
    let action = || format!("reading the NVM state of {serial}");
    let latest: Option<NvmRow> = sqlx::query_as(
        "SELECT id, nvm_state, nvm_contents FROM runs
         WHERE serial = ? AND nvm_state IS NOT NULL
         ORDER BY started_at DESC, id DESC LIMIT 1",
    )
    .bind(serial.as_str())
    .fetch_optional(&mut *conn)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    let Some(latest) = latest else {
        return Ok(None);
    };
    let current: Vec<CurrentRow> = sqlx::query_as(
        "SELECT cs.run_id, o.channel_index, o.value AS offset_v, g.value AS gain
         FROM current_coefficients cc
         JOIN coefficient_sets cs ON cs.id = cc.set_id
         JOIN coefficients o ON o.set_id = cs.id AND o.coefficient = 'offset'
         JOIN coefficients g ON g.set_id = cs.id AND g.channel_index = o.channel_index
                            AND g.coefficient = 'gain'
         WHERE cc.serial = ? AND cc.kind = 'channel'
         ORDER BY o.channel_index",
    )
    .bind(serial.as_str())
    .fetch_all(&mut *conn)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    view_of(&latest, &current).map(Some)
}

/// The NVM views of `serials` (one page of the device list) in two queries, whatever their
/// number; a device no run touched is absent.
pub(super) async fn nvm_views(
    conn: &mut SqliteConnection,
    serials: &[&str],
) -> Result<HashMap<String, NvmView>, StorageError> {
    let action = || format!("reading the NVM state of {} devices", serials.len());
    let list = serde_json::to_string(serials).map_err(|e| StorageError::InvalidRecord {
        what: "a list of serials".into(),
        problem: e.to_string(),
    })?;
    let latest: Vec<NvmRow> = sqlx::query_as(
        "SELECT p.value AS serial, r.id, r.nvm_state, r.nvm_contents
         FROM json_each(?) p
         JOIN runs r ON r.id = (
             SELECT n.id FROM runs n WHERE n.serial = p.value AND n.nvm_state IS NOT NULL
             ORDER BY n.started_at DESC, n.id DESC LIMIT 1)",
    )
    .bind(&list)
    .fetch_all(&mut *conn)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    if latest.is_empty() {
        return Ok(HashMap::new());
    }
    let current: Vec<CurrentRow> = sqlx::query_as(
        "SELECT cc.serial, cs.run_id, o.channel_index, o.value AS offset_v, g.value AS gain
         FROM json_each(?) p
         JOIN current_coefficients cc ON cc.serial = p.value AND cc.kind = 'channel'
         JOIN coefficient_sets cs ON cs.id = cc.set_id
         JOIN coefficients o ON o.set_id = cs.id AND o.coefficient = 'offset'
         JOIN coefficients g ON g.set_id = cs.id AND g.channel_index = o.channel_index
                            AND g.coefficient = 'gain'
         ORDER BY cc.serial, o.channel_index",
    )
    .bind(&list)
    .fetch_all(&mut *conn)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    let mut by_serial: HashMap<String, Vec<CurrentRow>> = HashMap::new();
    for row in current {
        by_serial.entry(row.serial.clone()).or_default().push(row);
    }
    let mut views = HashMap::with_capacity(latest.len());
    for row in &latest {
        let current = by_serial.get(&row.serial).map_or(&[][..], Vec::as_slice);
        views.insert(row.serial.clone(), view_of(row, current)?);
    }
    Ok(views)
}

/// The view of the latest NVM run `latest` against the device's `current` channel set.
fn view_of(latest: &NvmRow, current: &[CurrentRow]) -> Result<NvmView, StorageError> {
    let contents: Option<Vec<ChannelCoefficients>> = match &latest.nvm_contents {
        Some(text) => Some(
            serde_json::from_str(text).map_err(|e| StorageError::Corrupt {
                what: format!("NVM contents of run {}", latest.id),
                problem: e.to_string(),
            })?,
        ),
        None => None,
    };
    let current_run = current.first().map(|c| c.run_id);
    let holds = match (&contents, current_run) {
        (Some(table), Some(_)) => current.iter().all(|c| {
            usize::try_from(c.channel_index)
                .ok()
                .and_then(|i| table.get(i))
                .is_some_and(|n| {
                    n.offset_v.to_bits() == c.offset_v.to_bits()
                        && n.gain.to_bits() == c.gain.to_bits()
                })
        }),
        _ => false,
    };
    Ok(NvmView {
        state: latest.nvm_state,
        run_id: latest.id,
        holds_current_set: holds,
        message: message(latest.nvm_state, latest.id, holds, current_run),
    })
}

/// The NVM state in words.
fn message(state: NvmState, run_id: i64, holds: bool, current_run: Option<i64>) -> String {
    let current = match current_run {
        Some(id) => format!("the current channel set (run {id})"),
        None => "a current channel set (the device has none)".to_owned(),
    };
    match (state, holds) {
        (NvmState::New, true) => {
            format!("the block's NVM holds {current}, written and read back by run {run_id}")
        }
        (NvmState::New, false) => format!(
            "the block's NVM holds the set run {run_id} wrote and read back, which is not \
             {current}"
        ),
        (NvmState::Restored, true) => format!(
            "run {run_id} could not verify its set and restored the previous NVM contents \
             (read back), which are {current}"
        ),
        (NvmState::Restored, false) => format!(
            "the block's NVM does not hold {current}: run {run_id} could not verify its set \
             and restored the previous NVM contents (read back), which are not that set"
        ),
        (NvmState::Unverified, _) => format!(
            "the block's NVM matches no stored set: run {run_id} wrote it and verified neither \
             its new set nor the previous contents (or stopped while writing); recalibrate the \
             block before use"
        ),
    }
}
