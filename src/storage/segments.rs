//! Recorded sensor segments of a run (table `sensor_segments` of
//! `migrations/20261212180100_add_sensor_segments.sql`): per segment its spec (id, use,
//! down and north directions, table rate) and its raw samples, six little-endian `f64` per
//! sample (f x, y, z in m/s², then ω x, y, z in rad/s), so `strapcal export RUN_ID --samples`
//! can write them back bit for bit; and the temperatures recorded with them (column
//! `temperatures` of `migrations/20261220100000_sensor_segment_temperatures.sql`: per sample
//! the nominal volts of the two temperature channels, two `f64`; NULL when none were
//! recorded, as in runs stored before the column).

use nalgebra::Vector3;
use strapcal_procedures::sensor::segments::{SegmentSpec, SegmentUse};

use super::write::require_running;
use super::{StorageError, Store};
use crate::sensor_csv::SegmentRecording;

/// Bytes per stored sample: six `f64`.
const SAMPLE_BYTES: usize = 6 * 8;
/// Bytes per stored temperature sample: two `f64`.
const TEMPERATURE_BYTES: usize = 2 * 8;

type SegmentRow = (
    i64,
    String,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    f64,
    i64,
    Vec<u8>,
    Option<Vec<u8>>,
);

impl Store {
    /// Stores the recorded segments of running run `run_id`, in one transaction, all or none.
    ///
    /// Refused (naming the run and the segment): fewer than 2 samples, a non-finite sample or
    /// spec value, a segment id given twice; a run that does not exist or is not running.
    pub async fn add_sensor_segments(
        &self,
        run_id: i64,
        segments: &[SegmentRecording],
    ) -> Result<(), StorageError> {
        check_segments(run_id, segments)?;
        let action = || format!("storing the sensor segments of run {run_id}");
        let mut tx = self
            .pool
            .begin_with("BEGIN IMMEDIATE")
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        require_running(&mut tx, run_id, "adding sensor segments").await?;
        for segment in segments {
            let spec = &segment.spec;
            let down = spec.down_block();
            let north = spec.north_block();
            let rate = spec.table_rate_block_rad_per_s;
            let blob: Vec<u8> = segment
                .samples
                .iter()
                .flatten()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let temperatures: Option<Vec<u8>> = (!segment.temperature_v.is_empty()).then(|| {
                segment
                    .temperature_v
                    .iter()
                    .flatten()
                    .flat_map(|v| v.to_le_bytes())
                    .collect()
            });
            sqlx::query(
                "INSERT INTO sensor_segments (run_id, segment, use, down_x, down_y, down_z,
                                              north_x, north_y, north_z, rate_x, rate_y, rate_z,
                                              samples, data, temperatures)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(i64::from(spec.id))
            .bind(spec.use_.as_str())
            .bind(down.x)
            .bind(down.y)
            .bind(down.z)
            .bind(north.x)
            .bind(north.y)
            .bind(north.z)
            .bind(rate.x)
            .bind(rate.y)
            .bind(rate.z)
            .bind(segment.samples.len() as i64)
            .bind(blob)
            .bind(temperatures)
            .execute(&mut *tx)
            .await
            .map_err(|e| {
                StorageError::query(format!("storing segment {} of run {run_id}", spec.id), e)
            })?;
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))
    }

    /// The recorded segments of run `run_id`, ordered by segment id (empty if it has none).
    pub async fn sensor_segments(
        &self,
        run_id: i64,
    ) -> Result<Vec<SegmentRecording>, StorageError> {
        let action = || format!("reading the sensor segments of run {run_id}");
        let rows: Vec<SegmentRow> = sqlx::query_as(
            "SELECT segment, use, down_x, down_y, down_z, north_x, north_y, north_z,
                    rate_x, rate_y, rate_z, samples, data, temperatures
             FROM sensor_segments WHERE run_id = ? ORDER BY segment",
        )
        .bind(run_id)
        .fetch_all(&self.reader)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        rows.into_iter().map(|row| decode(run_id, row)).collect()
    }
}

fn decode(run_id: i64, row: SegmentRow) -> Result<SegmentRecording, StorageError> {
    let (segment, use_, dx, dy, dz, nx, ny, nz, rx, ry, rz, samples, data, temperatures) = row;
    let corrupt = |problem: String| StorageError::Corrupt {
        what: format!("sensor segment {segment} of run {run_id}"),
        problem,
    };
    let id = u32::try_from(segment).map_err(|_| corrupt("segment id out of range".into()))?;
    let use_ = SegmentUse::parse(&use_).ok_or_else(|| corrupt(format!("use {use_:?}")))?;
    let c = SegmentSpec::orientation_from_down_north(
        &Vector3::new(dx, dy, dz),
        &Vector3::new(nx, ny, nz),
        id as usize,
    )
    .map_err(|e| corrupt(e.to_string()))?;
    if usize::try_from(samples)
        .ok()
        .and_then(|n| n.checked_mul(SAMPLE_BYTES))
        != Some(data.len())
    {
        return Err(corrupt(format!(
            "{} data bytes for {samples} samples",
            data.len()
        )));
    }
    let samples = data
        .chunks_exact(SAMPLE_BYTES)
        .map(|chunk| std::array::from_fn(|k| f64_at(chunk, k)))
        .collect::<Vec<[f64; 6]>>();
    let temperature_v = match temperatures {
        None => Vec::new(),
        Some(bytes) if bytes.len() == samples.len() * TEMPERATURE_BYTES => bytes
            .chunks_exact(TEMPERATURE_BYTES)
            .map(|chunk| std::array::from_fn(|k| f64_at(chunk, k)))
            .collect(),
        Some(bytes) => {
            return Err(corrupt(format!(
                "{} temperature bytes for {} samples",
                bytes.len(),
                samples.len()
            )));
        }
    };
    Ok(SegmentRecording {
        spec: SegmentSpec {
            id,
            use_,
            c_block_from_ned: c,
            table_rate_block_rad_per_s: Vector3::new(rx, ry, rz),
        },
        samples,
        temperature_v,
    })
}

/// The `k`-th little-endian `f64` of `chunk`.
fn f64_at(chunk: &[u8], k: usize) -> f64 {
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(&chunk[8 * k..8 * k + 8]);
    f64::from_le_bytes(bytes)
}

/// SQLite stores NaN as NULL: refuse non-finite numbers (and short segments) up front.
fn check_segments(run_id: i64, segments: &[SegmentRecording]) -> Result<(), StorageError> {
    let mut ids = std::collections::HashSet::new();
    for segment in segments {
        let spec = &segment.spec;
        let invalid = |problem: String| StorageError::InvalidRecord {
            what: format!("sensor segment {} of run {run_id}", spec.id),
            problem,
        };
        if !ids.insert(spec.id) {
            return Err(invalid("the segment id appears twice".into()));
        }
        if segment.samples.len() < 2 {
            return Err(invalid(format!(
                "{} sample(s), need at least 2",
                segment.samples.len()
            )));
        }
        let spec_numbers = spec
            .c_block_from_ned
            .matrix()
            .iter()
            .chain(spec.table_rate_block_rad_per_s.iter());
        if spec_numbers.into_iter().any(|v| !v.is_finite()) {
            return Err(invalid("non-finite orientation or table rate".into()));
        }
        if let Some(k) = segment
            .samples
            .iter()
            .position(|s| s.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid(format!("sample {k} is not finite")));
        }
        let t = &segment.temperature_v;
        if !t.is_empty() && t.len() != segment.samples.len() {
            return Err(invalid(format!(
                "{} temperature(s) for {} samples (one per sample, or none)",
                t.len(),
                segment.samples.len()
            )));
        }
        if let Some(k) = t.iter().position(|s| s.iter().any(|v| !v.is_finite())) {
            return Err(invalid(format!(
                "the temperature of sample {k} is not finite"
            )));
        }
    }
    Ok(())
}
