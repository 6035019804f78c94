//! Models written into blocks (migration `20261221100000_model_writes.sql`): each attempt
//! to write a block's NVM image, with the image as sent and what the block reported.

use serde::{Deserialize, Serialize};
use strapcal_drivers::SerialNumber;

use super::{StorageError, Store};

/// A write about to be recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct NewModelWrite {
    /// The block.
    pub serial: SerialNumber,
    /// The run it followed (or preceded, for an acceptance run's flashing).
    pub run_id: Option<i64>,
    /// The station.
    pub station_id: String,
    /// The image as sent.
    pub image: Vec<u8>,
    /// `Some((slot, generation))` when the block reported the image active afterwards.
    pub active: Option<(u8, u32)>,
    /// Wall time of the chunk writes, ms.
    pub write_ms: Option<f64>,
    /// Wall time of the read-back, ms.
    pub read_ms: Option<f64>,
    /// What happened, for people.
    pub message: String,
}

/// A recorded write, as served (`model` in the coefficients view).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, sqlx::FromRow)]
pub struct ModelWriteView {
    /// Its id.
    pub id: i64,
    /// The run it followed.
    pub run_id: Option<i64>,
    /// When (RFC 3339 UTC).
    pub written_at: String,
    /// The station.
    pub station_id: String,
    /// `active` or `failed`.
    pub outcome: String,
    /// The slot written (0 = A, 1 = B), when active.
    pub slot: Option<i64>,
    /// The commit's generation, when active.
    pub generation: Option<i64>,
    /// Image bytes.
    pub image_len: i64,
    /// The image's CRC-32C.
    pub image_crc: i64,
    /// Wall time of the chunk writes, ms.
    pub write_ms: Option<f64>,
    /// Wall time of the read-back, ms.
    pub read_ms: Option<f64>,
    /// What happened.
    pub message: String,
}

const SELECT: &str = "SELECT id, run_id, written_at, station_id, outcome, slot, generation,
    image_len, image_crc, write_ms, read_ms, message FROM model_writes";

impl Store {
    /// Records a write; returns its id.
    pub async fn record_model_write(&self, w: &NewModelWrite) -> Result<i64, StorageError> {
        let crc = w
            .image
            .get(12..16)
            .map_or(0, |b| u32::from_le_bytes(b.try_into().expect("4 bytes")));
        let id: (i64,) = sqlx::query_as(
            "INSERT INTO model_writes (serial, run_id, written_at, station_id, outcome, slot,
                 generation, image_len, image_crc, image, write_ms, read_ms, message)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(w.serial.as_str())
        .bind(w.run_id)
        .bind(chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Micros, true))
        .bind(&w.station_id)
        .bind(if w.active.is_some() {
            "active"
        } else {
            "failed"
        })
        .bind(w.active.map(|(slot, _)| i64::from(slot)))
        .bind(w.active.map(|(_, generation)| i64::from(generation)))
        .bind(w.image.len() as i64)
        .bind(i64::from(crc))
        .bind(&w.image)
        .bind(w.write_ms)
        .bind(w.read_ms)
        .bind(&w.message)
        .fetch_one(&self.pool)
        .await
        .map_err(|e| StorageError::query(format!("recording a model write of {}", w.serial), e))?;
        Ok(id.0)
    }

    /// The latest write of `serial` (`None`: never written).
    pub async fn latest_model_write(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<ModelWriteView>, StorageError> {
        sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SELECT} WHERE serial = ? ORDER BY id DESC LIMIT 1"
        )))
        .bind(serial.as_str())
        .fetch_optional(&self.reader)
        .await
        .map_err(|e| StorageError::query(format!("reading the model writes of {serial}"), e))
    }

    /// The image of the latest write of `serial` the block reported active.
    pub async fn latest_active_image(
        &self,
        serial: &SerialNumber,
    ) -> Result<Option<(i64, Vec<u8>)>, StorageError> {
        sqlx::query_as(
            "SELECT id, image FROM model_writes WHERE serial = ? AND outcome = 'active'
             ORDER BY id DESC LIMIT 1",
        )
        .bind(serial.as_str())
        .fetch_optional(&self.reader)
        .await
        .map_err(|e| StorageError::query(format!("reading the model writes of {serial}"), e))
    }
}
