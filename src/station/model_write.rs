//! Writing the block's model into its NVM after a passing `full` or `thermal` run (protocol
//! v2, `docs/protocol.md` §10.4): the image is built from the device's current stored sets
//! (`crate::model_image`, which refuses a stale combination), written into the slot the
//! block does not run on, read back, activated, and the attempt recorded (`model_writes`).
//! A v1 board keeps only its channel coefficients, as before.

use strapcal_drivers::board::capability;
use strapcal_drivers::nvm::transfer::{slot_name, write_image};
use strapcal_drivers::{Board, Identity, SerialNumber};

use crate::config::Config;
use crate::model_image::{Builder, software_version};
use crate::storage::{NewModelWrite, Store};

/// What the model write did, for the run report.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelWrite {
    /// Whether the block now runs the new model.
    pub active: bool,
    /// What happened, for people.
    pub message: String,
}

/// Writes the current model of `serial` into `board` if it speaks protocol v2 with the
/// model image; `None` for a board without it.
pub async fn write_current_model(
    board: &mut dyn Board,
    identity: &Identity,
    config: &Config,
    store: &Store,
    serial: &SerialNumber,
    run_id: Option<i64>,
) -> anyhow::Result<Option<ModelWrite>> {
    if !identity.has_capability(capability::MODEL_IMAGE) {
        return Ok(None);
    }
    let builder = Builder {
        config,
        software_version: software_version(),
    };
    let built = match store.model_sources(serial).await? {
        Some(sources) => builder.build(&sources).map_err(|e| e.to_string()),
        None => Err(format!("{serial} has no stored set")),
    };
    let image = match built.and_then(|m| m.encode().map_err(|e| e.to_string())) {
        Ok(image) => image,
        Err(message) => {
            // Nothing was sent: nothing to record but the reason.
            tracing::warn!(%serial, "no model written: {message}");
            return Ok(Some(ModelWrite {
                active: false,
                message: format!("no model written: {message}"),
            }));
        }
    };
    let mut record = NewModelWrite {
        serial: serial.clone(),
        run_id,
        station_id: config.station.station_id.clone(),
        image,
        active: None,
        write_ms: None,
        read_ms: None,
        message: String::new(),
    };
    let outcome = match write_image(board, &record.image).await {
        Ok(report) => {
            record.active = Some((report.slot, report.generation));
            record.write_ms = Some(report.write_time.as_secs_f64() * 1e3);
            record.read_ms = Some(report.read_time.as_secs_f64() * 1e3);
            record.message = format!(
                "model written to slot {} (generation {}), {} bytes in {} chunks, CRC-32C \
                 0x{:08X}, read back and active",
                slot_name(report.slot),
                report.generation,
                report.image_len,
                report.chunks,
                report.image_crc
            );
            ModelWrite {
                active: true,
                message: record.message.clone(),
            }
        }
        Err(e) => {
            record.message = format!("model write failed, the previous model stays active: {e}");
            ModelWrite {
                active: false,
                message: record.message.clone(),
            }
        }
    };
    store.record_model_write(&record).await?;
    Ok(Some(outcome))
}

/// `; model written …` for the progress line, or nothing.
pub(super) fn note(write: &Option<ModelWrite>) -> String {
    write
        .as_ref()
        .map(|w| format!("; {}", w.message))
        .unwrap_or_default()
}
