//! What a block's NVM image is built from (`src/model_image`): the device's current sets with
//! their ids and the JSON text each is stored as, read in one transaction so the image never
//! mixes sets of two moments.

use sha2::{Digest, Sha256};
use strapcal_drivers::SerialNumber;

use super::{CoefficientsView, StorageError, Store};

/// One stored set: its id, run and the SHA-256 of its JSON as stored (`docs/nvm.md` §3.7).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredSetId {
    /// The set's id in its table.
    pub set_id: i64,
    /// The run that produced it.
    pub run_id: i64,
    /// SHA-256 of the stored JSON.
    pub sha256: [u8; 32],
}

/// The device's current sets, with their ids.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSources {
    /// The coefficients as served (channels, accelerometer, gyro, thermal).
    pub coefficients: CoefficientsView,
    /// The channel set's id (`None`: no channel set).
    pub channel_set: Option<StoredSetId>,
    /// The accelerometer set's id.
    pub accelerometer_set: Option<StoredSetId>,
    /// The gyro set's id.
    pub gyro_set: Option<StoredSetId>,
    /// The thermal set's id.
    pub thermal_set: Option<StoredSetId>,
}

#[derive(sqlx::FromRow)]
struct IdRow {
    id: i64,
    run_id: i64,
    json: String,
}

/// SHA-256 of `text`.
pub fn sha256(text: &str) -> [u8; 32] {
    Sha256::digest(text.as_bytes()).into()
}

/// The JSON a channel set is hashed as: `[{"offset_v":…,"gain":…}, …]` in channel order.
pub fn channel_set_json(channels: &[(f64, f64)]) -> String {
    let entries: Vec<serde_json::Value> = channels
        .iter()
        .map(|(offset_v, gain)| serde_json::json!({"offset_v": offset_v, "gain": gain}))
        .collect();
    serde_json::Value::Array(entries).to_string()
}

impl Store {
    /// The current sets of `serial` and their ids (`None`: an unknown serial or one without
    /// any set).
    pub async fn model_sources(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<ModelSources>, StorageError> {
        let Some(coefficients) = self.current_coefficients(serial).await? else {
            return Ok(None);
        };
        let action = || format!("reading the set ids of {serial}");
        let channel: Option<(i64, i64)> = sqlx::query_as(
            "SELECT cs.id, cs.run_id FROM current_coefficients cc
             JOIN coefficient_sets cs ON cs.id = cc.set_id
             WHERE cc.serial = ? AND cc.kind = 'channel'",
        )
        .bind(serial.as_str())
        .fetch_optional(&self.reader)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let sensor = |kind: &'static str| {
            sqlx::query_as::<_, IdRow>(
                "SELECT s.id, s.run_id, s.estimate AS json FROM current_sensor_sets c
                 JOIN sensor_sets s ON s.id = c.set_id WHERE c.serial = ? AND s.kind = ?",
            )
            .bind(serial.as_str())
            .bind(kind)
            .fetch_optional(&self.reader)
        };
        let accel = sensor("accelerometer")
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let gyro = sensor("gyro")
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let thermal: Option<IdRow> = sqlx::query_as(
            "SELECT t.id, t.run_id, t.model AS json FROM current_thermal_sets c
             JOIN thermal_sets t ON t.id = c.set_id WHERE c.serial = ?",
        )
        .bind(serial.as_str())
        .fetch_optional(&self.reader)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let stored = |row: IdRow| StoredSetId {
            set_id: row.id,
            run_id: row.run_id,
            sha256: sha256(&row.json),
        };
        let channel_json = channel_set_json(
            &coefficients
                .channels
                .iter()
                .map(|c| (c.offset_v, c.gain))
                .collect::<Vec<_>>(),
        );
        Ok(Some(ModelSources {
            channel_set: channel.map(|(set_id, run_id)| StoredSetId {
                set_id,
                run_id,
                sha256: sha256(&channel_json),
            }),
            accelerometer_set: accel.map(stored),
            gyro_set: gyro.map(stored),
            thermal_set: thermal.map(stored),
            coefficients,
        }))
    }

    /// Which stored set of `kind` (`channels`, `accelerometer`, `gyro`, `thermal`) has id
    /// `set_id` for `serial`, with its run and hash; `None` if there is none.
    pub async fn stored_set(
        &self,
        serial: &SerialNumber,
        kind: &str,
        set_id: i64,
    ) -> Result<Option<StoredSetId>, StorageError> {
        let action = || format!("reading {kind} set {set_id} of {serial}");
        let row: Option<IdRow> = match kind {
            "accelerometer" | "gyro" => sqlx::query_as(
                "SELECT id, run_id, estimate AS json FROM sensor_sets
                 WHERE id = ? AND serial = ? AND kind = ?",
            )
            .bind(set_id)
            .bind(serial.as_str())
            .bind(kind)
            .fetch_optional(&self.reader)
            .await
            .map_err(|e| StorageError::query(action(), e))?,
            "thermal" => sqlx::query_as(
                "SELECT id, run_id, model AS json FROM thermal_sets WHERE id = ? AND serial = ?",
            )
            .bind(set_id)
            .bind(serial.as_str())
            .fetch_optional(&self.reader)
            .await
            .map_err(|e| StorageError::query(action(), e))?,
            "channels" => {
                let run: Option<(i64,)> = sqlx::query_as(
                    "SELECT run_id FROM coefficient_sets WHERE id = ? AND serial = ?",
                )
                .bind(set_id)
                .bind(serial.as_str())
                .fetch_optional(&self.reader)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
                let Some((run_id,)) = run else {
                    return Ok(None);
                };
                let rows: Vec<(f64, f64)> = sqlx::query_as(
                    "SELECT o.value, g.value FROM coefficients o
                     JOIN coefficients g ON g.set_id = o.set_id
                         AND g.channel_index = o.channel_index AND g.coefficient = 'gain'
                     WHERE o.set_id = ? AND o.coefficient = 'offset' ORDER BY o.channel_index",
                )
                .bind(set_id)
                .fetch_all(&self.reader)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
                Some(IdRow {
                    id: set_id,
                    run_id,
                    json: channel_set_json(&rows),
                })
            }
            _ => None,
        };
        Ok(row.map(|row| StoredSetId {
            set_id: row.id,
            run_id: row.run_id,
            sha256: sha256(&row.json),
        }))
    }
}
