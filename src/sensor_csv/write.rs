//! The sensor-CSV writer: the title and metadata comment lines, then header and rows
//! through the `csv` crate.

use std::io::Write;

use super::{CsvMetadata, SegmentRecording, column_names, temperature_columns};

/// Writes `segments` as a sensor CSV: a title comment, the metadata comments that are set,
/// the header, then one row per sample (segment columns repeated on every row). A serial
/// number with a line break (it could not be read back) is refused.
pub fn write_segments<W: Write>(
    mut out: W,
    metadata: &CsvMetadata,
    segments: &[SegmentRecording],
) -> std::io::Result<()> {
    writeln!(out, "# strapcal sensor segments (docs/sensor-csv.md)")?;
    if let Some(serial) = &metadata.serial {
        if serial.contains(['\n', '\r']) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("serial number {serial:?} contains a line break"),
            ));
        }
        writeln!(out, "# serial = {serial}")?;
    }
    if let Some(run_id) = metadata.run_id {
        writeln!(out, "# run_id = {run_id}")?;
    }
    let numbers = [
        ("latitude_deg", metadata.latitude_deg),
        ("height_m", metadata.height_m),
        ("gravity_mps2", metadata.gravity_mps2),
        ("sample_rate_hz", metadata.sample_rate_hz),
    ];
    for (key, value) in numbers {
        if let Some(value) = value {
            writeln!(out, "# {key} = {value}")?;
        }
    }
    if let Some(n) = metadata.dwell_samples {
        writeln!(out, "# dwell_samples = {n}")?;
    }
    if let Some(ppm) = metadata.table_rate_u_ppm {
        writeln!(out, "# table_rate_u_ppm = {ppm}")?;
    }
    let transfer = [
        ("temperature_v_per_c", metadata.temperature_v_per_c),
        ("temperature_offset_v", metadata.temperature_offset_v),
    ];
    for (key, value) in transfer {
        if let Some(value) = value {
            writeln!(out, "# {key} = {value}")?;
        }
    }
    let mut csv = csv::Writer::from_writer(out);
    let mut header: Vec<String> = column_names().into_iter().map(str::to_owned).collect();
    if let Some([a, g]) = &metadata.temperature_channels {
        header.extend(temperature_columns(a, g));
    }
    csv.write_record(&header)?;
    for segment in segments {
        write_rows(&mut csv, metadata, segment)?;
    }
    csv.flush()
}

/// The rows of one segment (no header), as [`write_segments`] writes them: a streamed
/// writer sends [`write_segments`] of no segment first, then this per segment.
pub fn segment_rows(
    metadata: &CsvMetadata,
    segment: &SegmentRecording,
) -> std::io::Result<Vec<u8>> {
    let mut csv = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    write_rows(&mut csv, metadata, segment)?;
    csv.into_inner().map_err(|e| e.into_error())
}

/// With `metadata.temperature_channels`, each row ends in its temperature cells: the two
/// volts and their nominal °C (empty when the segment has not one temperature per sample,
/// °C empty without the nominal transfer).
fn write_rows<W: Write>(
    csv: &mut csv::Writer<W>,
    metadata: &CsvMetadata,
    segment: &SegmentRecording,
) -> std::io::Result<()> {
    let spec = &segment.spec;
    let down = spec.down_block();
    let north = spec.north_block();
    let rate = spec.table_rate_block_rad_per_s;
    let mut prefix: Vec<String> = Vec::with_capacity(11);
    prefix.push(spec.id.to_string());
    prefix.push(spec.use_.as_str().to_owned());
    for v in down.iter().chain(north.iter()).chain(rate.iter()) {
        prefix.push(number(*v));
    }
    let mut cell = String::new();
    // A segment's temperatures are written when there is one per sample (else its cells stay
    // empty: every row of a segment has them or none does).
    let temperatures = metadata.temperature_channels.is_some();
    let with_temperatures = segment.temperature_v.len() == segment.samples.len();
    for (k, sample) in segment.samples.iter().enumerate() {
        for p in &prefix {
            csv.write_field(p)?;
        }
        for v in sample {
            cell.clear();
            push_number(&mut cell, *v);
            csv.write_field(&cell)?;
        }
        if temperatures {
            let t = segment.temperature_v.get(k).filter(|_| with_temperatures);
            let cells = [
                t.map(|t| t[0]),
                t.map(|t| t[1]),
                t.and_then(|t| metadata.nominal_c(t[0])),
                t.and_then(|t| metadata.nominal_c(t[1])),
            ];
            for v in cells {
                cell.clear();
                if let Some(v) = v {
                    push_number(&mut cell, v);
                }
                csv.write_field(&cell)?;
            }
        }
        csv.write_record(None::<&[u8]>)?;
    }
    Ok(())
}

fn number(v: f64) -> String {
    let mut s = String::new();
    push_number(&mut s, v);
    s
}

/// Appends `v` in the shortest form that reads back to the same `f64`: plain decimal
/// (`{}`), or exponent form (`{:e}`, e.g. `2.15e-5`) for magnitudes below 1e-4 or from 1e15
/// on, where the plain form would be a long run of zeros.
pub fn push_number(out: &mut String, v: f64) {
    use std::fmt::Write as _;
    let a = v.abs();
    let _ = if a != 0.0 && !(1e-4..1e15).contains(&a) {
        write!(out, "{v:e}")
    } else {
        write!(out, "{v}")
    };
}
