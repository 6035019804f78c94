//! A stored run's recorded segments as CSV, shared by `strapcal export RUN_ID --samples` and
//! the run page's downloads (`GET /runs/{id}/samples.csv`, `GET /runs/{id}/segments.csv`):
//! the sensor CSV of every sample with the run's metadata ([`run_samples`]), and a summary
//! with one row per segment ([`write_segment_summary`]: its spec, sample count and the mean
//! of each reading).

use std::io::Write;

use super::{CsvMetadata, SegmentRecording};
use crate::storage::{StorageError, Store};

/// The header of the segment summary, exactly.
pub const SUMMARY_HEADER: &str = "segment,use,down_x,down_y,down_z,north_x,north_y,north_z,\
rate_x_rad_s,rate_y_rad_s,rate_z_rad_s,samples,mean_f_x_mps2,mean_f_y_mps2,mean_f_z_mps2,\
mean_w_x_rad_s,mean_w_y_rad_s,mean_w_z_rad_s";

/// A run's recorded segments and the metadata its sensor CSV carries.
#[derive(Debug, Clone)]
pub struct RunSegments {
    /// Serial, run id and the site of the run's stored `[sensors]` configuration.
    pub metadata: CsvMetadata,
    /// The segments, by segment id.
    pub segments: Vec<SegmentRecording>,
}

/// The recorded segments of run `run_id` with their metadata; `None` for an unknown run or a
/// run without recorded segments.
pub async fn run_samples(store: &Store, run_id: i64) -> Result<Option<RunSegments>, StorageError> {
    let segments = store.sensor_segments(run_id).await?;
    if segments.is_empty() {
        return Ok(None);
    }
    let Some(detail) = store.run_detail(run_id).await? else {
        return Ok(None);
    };
    let mut metadata = site_metadata(&detail.config_toml);
    temperature_metadata(&detail.config_toml, &mut metadata);
    metadata.serial = Some(detail.run.serial.to_string());
    metadata.run_id = Some(run_id);
    Ok(Some(RunSegments { metadata, segments }))
}

/// One row per segment: id, use, down, north, table rate, the number of samples and the
/// mean specific force (m/s²) and angular rate (rad/s), through the `csv` crate.
pub fn write_segment_summary<W: Write>(
    out: W,
    segments: &[SegmentRecording],
) -> std::io::Result<()> {
    let mut csv = csv::Writer::from_writer(out);
    csv.write_record(SUMMARY_HEADER.split(','))?;
    for segment in segments {
        let spec = &segment.spec;
        let mut row = vec![spec.id.to_string(), spec.use_.as_str().to_owned()];
        let numbers = spec
            .down_block()
            .iter()
            .chain(spec.north_block().iter())
            .chain(spec.table_rate_block_rad_per_s.iter())
            .copied()
            .collect::<Vec<f64>>();
        row.extend(numbers.into_iter().map(number));
        row.push(segment.samples.len().to_string());
        let n = segment.samples.len().max(1) as f64;
        for k in 0..6 {
            let mean = segment.samples.iter().map(|s| s[k]).sum::<f64>() / n;
            row.push(number(mean));
        }
        csv.write_record(&row)?;
    }
    csv.flush()
}

fn number(v: f64) -> String {
    let mut s = String::new();
    super::push_number(&mut s, v);
    s
}

/// The temperature columns of a run's export: the channels and nominal transfer of the
/// `[thermal]` section of its stored configuration, each key that is absent (or not of its
/// type) at its default (`ThermalConfig::default()`, what the run used), so every sensor
/// run's export has the columns, empty for samples stored without temperatures.
pub fn temperature_metadata(config_toml: &str, meta: &mut CsvMetadata) {
    let defaults = crate::config::ThermalConfig::default();
    let table = config_toml.parse::<toml::Table>().ok();
    let thermal = table
        .as_ref()
        .and_then(|t| t.get("thermal"))
        .and_then(toml::Value::as_table);
    let text = |key: &str, default: &str| {
        thermal
            .and_then(|t| t.get(key))
            .and_then(toml::Value::as_str)
            .unwrap_or(default)
            .to_owned()
    };
    let number = |key: &str, default: f64| {
        thermal
            .and_then(|t| t.get(key))
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .filter(|v| v.is_finite())
            .unwrap_or(default)
    };
    meta.temperature_channels = Some([
        text(
            "accel_temperature_channel",
            &defaults.accel_temperature_channel,
        ),
        text(
            "gyro_temperature_channel",
            &defaults.gyro_temperature_channel,
        ),
    ]);
    meta.temperature_v_per_c =
        Some(number("sensor_v_per_c", defaults.sensor_v_per_c)).filter(|&v| v != 0.0);
    meta.temperature_offset_v = Some(number("sensor_offset_v", defaults.sensor_offset_v));
}

/// latitude_deg, height_m, gravity_mps2, sample_rate_hz, dwell_samples (dwell_s × rate) and
/// table_rate_u_ppm of a `[sensors]` section, where present and numeric (anything else is
/// left out).
pub fn site_metadata(config_toml: &str) -> CsvMetadata {
    let mut meta = CsvMetadata::default();
    let Ok(table) = config_toml.parse::<toml::Table>() else {
        return meta;
    };
    let Some(sensors) = table.get("sensors").and_then(toml::Value::as_table) else {
        return meta;
    };
    let number = |key: &str| {
        sensors
            .get(key)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .filter(|v| v.is_finite())
    };
    meta.latitude_deg = number("latitude_deg");
    meta.height_m = number("height_m");
    meta.gravity_mps2 = number("gravity_mps2");
    meta.sample_rate_hz = number("sample_rate_hz").filter(|&r| r > 0.0);
    meta.dwell_samples = meta
        .sample_rate_hz
        .zip(number("dwell_s"))
        .map(|(rate, dwell)| (rate * dwell).round() as u64)
        .filter(|&n| n >= 2);
    meta.table_rate_u_ppm = number("table_rate_u_ppm");
    meta
}
