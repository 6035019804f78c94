//! The image for production (`strapcal nvm SERIAL --format bin|ihex|json`) and back
//! (`strapcal nvm decode FILE`): the raw bytes, Intel HEX (through the `ihex` crate, address 0
//! = the slot's first byte), or JSON with the bytes in hex and the decoded contents; and the
//! check of a file's metadata against the database.

use serde_json::{Value, json};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::nvm::{BlockModel, SetKind, decode};

use crate::storage::{StorageError, Store};

/// Bytes per Intel HEX data record.
const IHEX_RECORD: usize = 32;

/// An export format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageFormat {
    /// The image's bytes.
    Bin,
    /// Intel HEX, addresses from 0.
    Ihex,
    /// JSON: the bytes in hex, the CRC and the decoded contents.
    Json,
}

/// The file for `image` (whose decoded contents are `model`) in `format`.
pub fn render(image: &[u8], model: &BlockModel, format: ImageFormat) -> anyhow::Result<Vec<u8>> {
    Ok(match format {
        ImageFormat::Bin => image.to_vec(),
        ImageFormat::Ihex => {
            let mut records: Vec<ihex::Record> = image
                .chunks(IHEX_RECORD)
                .enumerate()
                .map(|(k, chunk)| ihex::Record::Data {
                    offset: (k * IHEX_RECORD) as u16,
                    value: chunk.to_vec(),
                })
                .collect();
            records.push(ihex::Record::EndOfFile);
            let mut text = ihex::create_object_file_representation(&records)
                .map_err(|e| anyhow::anyhow!("writing Intel HEX: {e}"))?;
            text.push('\n');
            text.into_bytes()
        }
        ImageFormat::Json => {
            let value = json!({
                "format": "strapcal NVM image",
                "layout_version": strapcal_drivers::nvm::LAYOUT_VERSION,
                "length": image.len(),
                "crc32c": format!("0x{:08X}", header_crc(image)),
                "image_hex": hex(image),
                "model": model_json(model),
            });
            let mut text = serde_json::to_string_pretty(&value)?;
            text.push('\n');
            text.into_bytes()
        }
    })
}

/// The image in a file of any of the three formats (told apart by their first byte).
pub fn read_file(bytes: &[u8], path: &str) -> anyhow::Result<Vec<u8>> {
    let text = || std::str::from_utf8(bytes).map_err(|_| anyhow::anyhow!("{path}: not text"));
    match bytes.first() {
        Some(b':') => {
            let mut image = Vec::new();
            for (k, record) in ihex::Reader::new(text()?).enumerate() {
                let record = record
                    .map_err(|e| anyhow::anyhow!("{path}: Intel HEX record {}: {e}", k + 1))?;
                match record {
                    ihex::Record::Data { offset, value } => {
                        let at = usize::from(offset);
                        if image.len() < at + value.len() {
                            image.resize(at + value.len(), 0xFF);
                        }
                        image[at..at + value.len()].copy_from_slice(&value);
                    }
                    ihex::Record::EndOfFile => break,
                    other => anyhow::bail!(
                        "{path}: Intel HEX record {} is {other:?}; an NVM image has data records \
                         from address 0 only",
                        k + 1
                    ),
                }
            }
            Ok(image)
        }
        Some(b'{') => {
            let value: Value = serde_json::from_str(text()?)
                .map_err(|e| anyhow::anyhow!("{path}: not JSON: {e}"))?;
            let hex_text = value["image_hex"]
                .as_str()
                .ok_or_else(|| anyhow::anyhow!("{path}: no \"image_hex\" string"))?;
            unhex(hex_text).ok_or_else(|| anyhow::anyhow!("{path}: \"image_hex\" is not hex"))
        }
        _ => Ok(bytes.to_vec()),
    }
}

fn header_crc(image: &[u8]) -> u32 {
    image
        .get(12..16)
        .map_or(0, |b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(text: &str) -> Option<Vec<u8>> {
    let text = text.trim();
    if !text.len().is_multiple_of(2) || !text.is_ascii() {
        return None;
    }
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).ok())
        .collect()
}

/// The decoded contents as JSON (the fields of `docs/nvm.md` §3, SI units).
pub fn model_json(m: &BlockModel) -> Value {
    json!({
        "channels": m.channels.iter().map(|c| json!({"offset_v": c.offset_v, "gain": c.gain})).collect::<Vec<_>>(),
        "axes": {"channel": m.axes.channel, "units_per_v": m.axes.units_per_v},
        "accelerometers": m.accelerometers.as_ref().map(|a| json!({
            "bias_mps2": a.bias_mps2,
            "scale_misalignment": a.scale_misalignment,
            "pendulosity": a.pendulosity.map(|p| json!({
                "chi_s2_per_m": p.chi_s2_per_m, "perpendicular_axis": p.perpendicular_axis})),
        })),
        "gyros": m.gyros.as_ref().map(|g| json!({
            "bias_rad_s": g.bias_rad_s,
            "scale_misalignment": g.scale_misalignment,
            "g_sensitivity_rad_s_per_mps2": g.g_sensitivity_rad_s_per_mps2,
        })),
        "thermal": m.thermal.iter().map(|g| json!({
            "group": g.target.name(),
            "index_sensor": g.index as u8,
            "t0_c": g.t0_c,
            "range_c": g.range_c,
            "margin_c": g.margin_c,
            "polynomials": g.polynomials.iter().map(|p| json!({
                "target": p.target, "coefficients": p.coefficients})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "temperature_sensors": m.temperature_sensors.iter().map(|t| json!({
            "role": t.role as u8, "channel": t.channel, "calibrated": t.calibrated,
            "v0_v": t.v0_v, "coefficients": t.coefficients, "range_v": t.range_v})).collect::<Vec<_>>(),
        "metadata": {
            "serial": m.metadata.serial,
            "station_id": m.metadata.station_id,
            "software_version": m.metadata.software_version,
            "calibrated_at": m.metadata.calibrated_at,
            "run_id": m.metadata.run_id,
            "sets": m.metadata.sets.iter().map(|s| json!({
                "kind": s.kind.name(), "set_id": s.set_id, "run_id": s.run_id,
                "sha256": hex(&s.sha256)})).collect::<Vec<_>>(),
        },
    })
}

/// How a file's sets compare with the database.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetCheck {
    /// The kind.
    pub kind: SetKind,
    /// The set id in the file.
    pub set_id: i64,
    /// What the database says: `matches`, `differs`, `not stored`.
    pub verdict: &'static str,
    /// Whether it is the device's current set of its kind.
    pub current: bool,
}

/// Checks every set the image names against the database: stored, same run, same SHA-256
/// of its JSON; and whether each is still current.
pub async fn check_against(
    store: &Store,
    model: &BlockModel,
) -> Result<Vec<SetCheck>, StorageError> {
    let Ok(serial) = SerialNumber::parse(&model.metadata.serial) else {
        return Ok(model
            .metadata
            .sets
            .iter()
            .map(|s| SetCheck {
                kind: s.kind,
                set_id: s.set_id,
                verdict: "not stored",
                current: false,
            })
            .collect());
    };
    let sources = store.model_sources(&serial).await?;
    let mut out = Vec::new();
    for s in &model.metadata.sets {
        let stored = store.stored_set(&serial, s.kind.name(), s.set_id).await?;
        let verdict = match stored {
            None => "not stored",
            Some(db) if db.run_id == s.run_id && db.sha256 == s.sha256 => "matches",
            Some(_) => "differs",
        };
        let current = sources.as_ref().is_some_and(|src| {
            let id = match s.kind {
                SetKind::Channels => &src.channel_set,
                SetKind::Accelerometers => &src.accelerometer_set,
                SetKind::Gyros => &src.gyro_set,
                SetKind::Thermal => &src.thermal_set,
            };
            id.as_ref().is_some_and(|id| id.set_id == s.set_id)
        });
        out.push(SetCheck {
            kind: s.kind,
            set_id: s.set_id,
            verdict,
            current,
        });
    }
    Ok(out)
}

/// Decodes a file's image (CRC and layout checked).
pub fn decode_file(bytes: &[u8], path: &str) -> anyhow::Result<(Vec<u8>, BlockModel)> {
    let image = read_file(bytes, path)?;
    let model = decode(&image).map_err(|e| anyhow::anyhow!("{path}: {e}"))?;
    Ok((image, model))
}
