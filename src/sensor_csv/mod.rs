//! The sensor-segment CSV (`docs/sensor-csv.md`): recorded segments of a run, one row per
//! sample, as written by `strapcal export RUN_ID --samples FILE.csv` and read by
//! `strapcal fit accel|gyro --input FILE.csv`.
//!
//! ```text
//! # strapcal sensor segments (docs/sensor-csv.md)
//! # serial = SB-0001
//! # run_id = 12
//! # latitude_deg = 55
//! segment,use,down_x,down_y,down_z,north_x,north_y,north_z,rate_x_rad_s,…,w_z_rad_s
//! 0,fit,1,0,0,0,1,0,0,0,0,-9.81,0.001,0.002,0.0001,-0.0002,0.00003
//! ```
//!
//! UTF-8 (an optional byte-order mark is skipped), comma-separated (RFC 4180, read and
//! written with the `csv` crate), optional leading `#` comment lines (`# key = value` lines
//! carry metadata, read strictly by [`metadata`]: `serial`, `run_id`, `latitude_deg`,
//! `height_m`, `gravity_mps2`), one header line exactly [`HEADER`], then one row per sample. The ten segment columns (id, use, down,
//! north, table rate) are the same on every row of a segment, and the rows of a segment are
//! contiguous. Directions are block-frame unit vectors (down: gravity; north orthogonal to
//! it); the table rate is block frame, rad/s, relative to the Earth (all zero: static). The
//! six readings are specific force (m/s²) and angular rate (rad/s), block frame.
//!
//! The reader and the writer are pure over [`BufRead`] / `Write`; [`parse`] reads bytes (the
//! fuzzing entry point). The reader never panics and its errors name the 1-based line and,
//! where there is one, the column. Duplicated data is refused ([`duplicates`]). Numbers are
//! written in the shortest representation that reads back to the same `f64` (`{}`, or `{:e}`
//! below 1e-4 and from 1e15 on), so the samples survive a write → read round trip bit for
//! bit.

use std::io::BufRead;

use nalgebra::Vector3;
use strapcal_procedures::sensor::segments::{SegmentSpec, SegmentUse};

use crate::csv_input::{csv_reader, error_line, skip_bom};

pub mod duplicates;
pub mod export;
pub mod metadata;
mod write;

pub use write::{push_number, segment_rows, write_segments};

/// The header line, exactly.
pub const HEADER: &str = "segment,use,down_x,down_y,down_z,north_x,north_y,north_z,\
rate_x_rad_s,rate_y_rad_s,rate_z_rad_s,f_x_mps2,f_y_mps2,f_z_mps2,w_x_rad_s,w_y_rad_s,w_z_rad_s";

/// Number of columns of [`HEADER`].
pub const COLUMNS: usize = 17;

/// The column names of [`HEADER`], in order.
pub fn column_names() -> Vec<&'static str> {
    HEADER.split(',').collect()
}

/// One recorded segment: what the block did and its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentRecording {
    /// Segment id, use, orientation and table rate.
    pub spec: SegmentSpec,
    /// Per sample: specific force x, y, z (m/s²) then angular rate x, y, z (rad/s), block
    /// frame.
    pub samples: Vec<[f64; 6]>,
    /// Per sample (same length as `samples`): the nominal volts of the accelerometers' and
    /// the gyros' temperature channels (`thermal.accel_temperature_channel`,
    /// `thermal.gyro_temperature_channel`); empty when they were not recorded (a board
    /// without either channel, a run stored before temperatures were recorded, a CSV
    /// without temperature cells).
    pub temperature_v: Vec<[f64; 2]>,
}

impl SegmentRecording {
    /// The mean nominal volts of the two temperature channels over the segment, [accel
    /// sensor, gyro sensor]; `None` when no temperatures were recorded.
    pub fn mean_temperature_v(&self) -> Option<[f64; 2]> {
        if self.temperature_v.is_empty() {
            return None;
        }
        let n = self.temperature_v.len() as f64;
        Some(std::array::from_fn(|k| {
            self.temperature_v.iter().map(|t| t[k]).sum::<f64>() / n
        }))
    }
}

/// The metadata of the leading `# key = value` comment lines (an unknown key is an error).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CsvMetadata {
    /// `# serial = …`: the block's serial number.
    pub serial: Option<String>,
    /// `# run_id = …`: the run the segments were recorded in.
    pub run_id: Option<i64>,
    /// `# latitude_deg = …`: station latitude, degrees north.
    pub latitude_deg: Option<f64>,
    /// `# height_m = …`: station height above the WGS-84 ellipsoid, m.
    pub height_m: Option<f64>,
    /// `# gravity_mps2 = …`: local gravity, m/s².
    pub gravity_mps2: Option<f64>,
    /// `# sample_rate_hz = …`: the rate the samples were taken at, Hz. With it, a rate
    /// segment's scatter is taken after the turning Earth rate, as the station does.
    pub sample_rate_hz: Option<f64>,
    /// `# dwell_samples = …`: the static dwell in samples, the window of a rate segment's
    /// scatter (`procedures::sensor::turning`).
    pub dwell_samples: Option<u64>,
    /// `# table_rate_u_ppm = …`: the table rate's standard uncertainty, ppm.
    pub table_rate_u_ppm: Option<f64>,
    /// The accelerometers' and the gyros' temperature channel (e.g. `t1`, `t2`): with them
    /// the header ends in the [`temperature_columns`] `t1_v,t2_v,t1_c_nominal,t2_c_nominal`
    /// (read from the header, not from a comment).
    pub temperature_channels: Option<[String; 2]>,
    /// `# temperature_v_per_c = …`: the nominal transfer of the temperature sensors, V/°C
    /// (`thermal.sensor_v_per_c`), for the `_c_nominal` columns.
    pub temperature_v_per_c: Option<f64>,
    /// `# temperature_offset_v = …`: their nominal output at 0 °C, V
    /// (`thermal.sensor_offset_v`).
    pub temperature_offset_v: Option<f64>,
}

impl CsvMetadata {
    /// Nominal °C of a temperature channel reading `v`, when the transfer is known.
    pub fn nominal_c(&self, v: f64) -> Option<f64> {
        let (slope, offset) = self.temperature_v_per_c.zip(self.temperature_offset_v)?;
        (slope != 0.0).then(|| (v - offset) / slope)
    }
}

/// The four temperature columns after [`HEADER`] for the temperature channels `a`
/// (accelerometers) and `g` (gyros): `{a}_v,{g}_v,{a}_c_nominal,{g}_c_nominal`.
pub fn temperature_columns(a: &str, g: &str) -> [String; 4] {
    [
        format!("{a}_v"),
        format!("{g}_v"),
        format!("{a}_c_nominal"),
        format!("{g}_c_nominal"),
    ]
}

/// Number of temperature columns ([`temperature_columns`]).
pub const TEMPERATURE_COLUMNS: usize = 4;

/// A whole file: metadata and segments, in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorCsv {
    /// The metadata comment lines.
    pub metadata: CsvMetadata,
    /// The segments.
    pub segments: Vec<SegmentRecording>,
    /// The lines of each segment, in the order of `segments`.
    pub lines: Vec<SegmentLines>,
}

/// The 1-based lines of a segment's first and last row.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SegmentLines {
    /// The first row.
    pub first: usize,
    /// The last row.
    pub last: usize,
}

impl std::fmt::Display for SegmentLines {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "lines {}–{}", self.first, self.last)
    }
}

/// Why a sensor CSV could not be read. `line` is 1-based; `column` is the header's name
/// of the offending column (with its 1-based position) where there is one.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// A line could not be read (I/O error or invalid UTF-8).
    #[error("line {line}: cannot read: {source}")]
    Io {
        /// The line.
        line: usize,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A line that does not fit the format.
    #[error("line {line}{}: {message}", column_text(*column))]
    Format {
        /// The line.
        line: usize,
        /// 0-based index of the column, if the problem is in one cell.
        column: Option<usize>,
        /// What is wrong.
        message: String,
    },
}

fn column_text(column: Option<usize>) -> String {
    const TEMPERATURE: [&str; TEMPERATURE_COLUMNS] = [
        "accelerometer temperature, V",
        "gyro temperature, V",
        "accelerometer temperature, nominal °C",
        "gyro temperature, nominal °C",
    ];
    let name = |c: usize| {
        column_names()
            .get(c)
            .copied()
            .or_else(|| TEMPERATURE.get(c.checked_sub(COLUMNS)?).copied())
    };
    match column.and_then(|c| name(c).map(|name| (c, name))) {
        Some((c, name)) => format!(", column {} ({name})", c + 1),
        None => String::new(),
    }
}

impl CsvError {
    fn at(line: usize, column: Option<usize>, message: impl Into<String>) -> Self {
        CsvError::Format {
            line,
            column,
            message: message.into(),
        }
    }

    /// The 1-based line of the error.
    pub fn line(&self) -> usize {
        match self {
            CsvError::Io { line, .. } | CsvError::Format { line, .. } => *line,
        }
    }
}

/// The parsed segment columns of one row (compared between the rows of a segment).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RowSpec {
    id: u32,
    use_: SegmentUse,
    down: [f64; 3],
    north: [f64; 3],
    rate: [f64; 3],
}

/// A segment being read.
struct Open {
    spec: RowSpec,
    first_line: usize,
    samples: Vec<[f64; 6]>,
    /// Per row its temperature cells, if it has them.
    temperatures: Vec<Option<[f64; 2]>>,
    lines: Vec<usize>,
}

/// Whether `cells` is the header: `Some(None)` exactly [`HEADER`], `Some(Some(channels))`
/// [`HEADER`] and the [`temperature_columns`] of `channels`, `None` anything else.
fn header_temperatures(cells: &[&str]) -> Option<Option<[String; 2]>> {
    let base = column_names();
    if cells.len() < COLUMNS || cells[..COLUMNS] != base[..] {
        return None;
    }
    match &cells[COLUMNS..] {
        [] => Some(None),
        [a, g, rest @ ..] if rest.len() == TEMPERATURE_COLUMNS - 2 => {
            let a = a.strip_suffix("_v").filter(|n| !n.is_empty())?;
            let g = g.strip_suffix("_v").filter(|n| !n.is_empty())?;
            let want = temperature_columns(a, g);
            (rest.iter().zip(&want[2..]).all(|(c, w)| c == w))
                .then(|| Some([a.to_owned(), g.to_owned()]))
        }
        _ => None,
    }
}

/// Reads a sensor CSV from bytes: [`read_segments`] over a slice (the fuzzing entry point,
/// no I/O).
pub fn parse(bytes: &[u8]) -> Result<SensorCsv, CsvError> {
    read_segments(bytes)
}

/// Reads a sensor CSV. Errors name the line and column: a malformed or unknown metadata
/// line, wrong header, wrong column count, a cell that is not a finite number (NaN and
/// infinities included), a bad `use`, a segment's columns changing between its rows, a
/// segment id appearing again after other segments, non-unit or non-orthogonal directions,
/// a segment with fewer than 2 samples, duplicated data ([`duplicates`]), no header at all.
pub fn read_segments<R: BufRead>(mut reader: R) -> Result<SensorCsv, CsvError> {
    skip_bom(&mut reader).map_err(|source| CsvError::Io { line: 1, source })?;
    let mut out = SensorCsv::default();
    let offset = metadata::read_preamble(&mut reader, &mut out.metadata)?;
    let mut csv = csv_reader(reader);
    let mut record = csv::StringRecord::new();
    let mut header_seen = false;
    let mut columns = COLUMNS;
    let mut open: Option<Open> = None;
    let mut seen_ids = std::collections::HashSet::new();
    let mut row_lines: Vec<Vec<usize>> = Vec::new();
    let mut last_line = offset;
    loop {
        match csv.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                let line = error_line(&e).map_or(last_line + 1, |l| offset + l as usize);
                return Err(CsvError::at(line, None, format!("cannot read: {e}")));
            }
        }
        let number = record
            .position()
            .map_or(last_line + 1, |p| offset + p.line() as usize);
        last_line = number;
        if !header_seen {
            let found: Vec<&str> = record.iter().collect();
            let Some(temperatures) = header_temperatures(&found) else {
                return Err(CsvError::at(
                    number,
                    None,
                    format!(
                        "expected the header line {HEADER:?} (optionally followed by the \
                         temperature columns \"t1_v,t2_v,t1_c_nominal,t2_c_nominal\", named \
                         after the temperature channels), found {:?}",
                        found.join(",")
                    ),
                ));
            };
            columns = COLUMNS
                + if temperatures.is_some() {
                    TEMPERATURE_COLUMNS
                } else {
                    0
                };
            out.metadata.temperature_channels = temperatures;
            header_seen = true;
            continue;
        }
        if record.len() == 1 && record[0].is_empty() {
            continue;
        }
        if record[0].starts_with('#') {
            return Err(CsvError::at(
                number,
                None,
                "comment lines are allowed only before the header",
            ));
        }
        let (spec, sample, temperature) = parse_row(&record, number, columns)?;
        match &mut open {
            Some(segment) if segment.spec.id == spec.id => {
                if let Some(column) = changed_column(&segment.spec, &spec) {
                    return Err(CsvError::at(
                        number,
                        Some(column),
                        format!(
                            "segment {} changes its {} from the value on line {} (a segment's \
                             columns must be the same on every row)",
                            spec.id,
                            column_names()[column],
                            segment.first_line
                        ),
                    ));
                }
                segment.samples.push(sample);
                segment.temperatures.push(temperature);
                segment.lines.push(number);
            }
            _ => {
                if let Some(done) = open.take() {
                    finish_into(done, &mut out, &mut row_lines)?;
                }
                if !seen_ids.insert(spec.id) {
                    return Err(CsvError::at(
                        number,
                        Some(0),
                        format!(
                            "segment {} appears again after other segments (the rows of a \
                             segment must be contiguous)",
                            spec.id
                        ),
                    ));
                }
                open = Some(Open {
                    spec,
                    first_line: number,
                    samples: vec![sample],
                    temperatures: vec![temperature],
                    lines: vec![number],
                });
            }
        }
    }
    if !header_seen {
        return Err(CsvError::at(
            last_line + 1,
            None,
            format!("no header line (expected {HEADER:?})"),
        ));
    }
    if let Some(done) = open.take() {
        finish_into(done, &mut out, &mut row_lines)?;
    }
    duplicates::check(&out.segments, &row_lines)?;
    Ok(out)
}

/// Finishes `segment` and appends it, its lines and its row lines.
fn finish_into(
    mut segment: Open,
    out: &mut SensorCsv,
    row_lines: &mut Vec<Vec<usize>>,
) -> Result<(), CsvError> {
    let lines = std::mem::take(&mut segment.lines);
    out.lines.push(SegmentLines {
        first: segment.first_line,
        last: lines.last().copied().unwrap_or(segment.first_line),
    });
    out.segments.push(finish(segment)?);
    row_lines.push(lines);
    Ok(())
}

type Row = (RowSpec, [f64; 6], Option<[f64; 2]>);

fn parse_row(cells: &csv::StringRecord, number: usize, columns: usize) -> Result<Row, CsvError> {
    if cells.len() != columns {
        return Err(CsvError::at(
            number,
            None,
            format!("{} column(s), the header has {columns}", cells.len()),
        ));
    }
    let id: u32 = cells[0].parse().map_err(|_| {
        CsvError::at(
            number,
            Some(0),
            format!("{:?} is not a segment number (0 … 4294967295)", &cells[0]),
        )
    })?;
    let use_ = SegmentUse::parse(&cells[1]).ok_or_else(|| {
        CsvError::at(
            number,
            Some(1),
            format!("{:?} is not \"fit\" or \"verify\"", &cells[1]),
        )
    })?;
    let mut values = [0.0; 15];
    for (k, value) in values.iter_mut().enumerate() {
        let column = k + 2;
        let cell = &cells[column];
        *value = match cell.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            Ok(_) => {
                return Err(CsvError::at(
                    number,
                    Some(column),
                    format!("{cell:?} is not a finite number"),
                ));
            }
            Err(_) => {
                return Err(CsvError::at(
                    number,
                    Some(column),
                    format!("{cell:?} is not a number"),
                ));
            }
        };
    }
    let spec = RowSpec {
        id,
        use_,
        down: [values[0], values[1], values[2]],
        north: [values[3], values[4], values[5]],
        rate: [values[6], values[7], values[8]],
    };
    let sample = [
        values[9], values[10], values[11], values[12], values[13], values[14],
    ];
    let temperature = if columns > COLUMNS {
        temperature_cells(cells, number)?
    } else {
        None
    };
    Ok((spec, sample, temperature))
}

/// The temperature cells of a row: both volts cells empty (`None`) or both finite numbers;
/// the nominal °C cells (derived, not read back) empty or finite numbers.
fn temperature_cells(
    cells: &csv::StringRecord,
    number: usize,
) -> Result<Option<[f64; 2]>, CsvError> {
    let mut values = [None; TEMPERATURE_COLUMNS];
    for (k, value) in values.iter_mut().enumerate() {
        let column = COLUMNS + k;
        let cell = cells[column].trim();
        if cell.is_empty() {
            continue;
        }
        *value = Some(cell.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
            CsvError::at(
                number,
                Some(column),
                format!("{cell:?} is not a finite number (a temperature cell is a number or empty)"),
            )
        })?);
    }
    match (values[0], values[1]) {
        (Some(a), Some(g)) => Ok(Some([a, g])),
        (None, None) => Ok(None),
        _ => Err(CsvError::at(
            number,
            Some(COLUMNS + usize::from(values[0].is_some())),
            "one temperature volts cell is empty and the other is not (both or neither)",
        )),
    }
}

/// The first segment column whose value differs, if any.
fn changed_column(a: &RowSpec, b: &RowSpec) -> Option<usize> {
    if a.use_ != b.use_ {
        return Some(1);
    }
    let va = a.down.iter().chain(&a.north).chain(&a.rate);
    let vb = b.down.iter().chain(&b.north).chain(&b.rate);
    va.zip(vb).position(|(x, y)| x != y).map(|k| k + 2)
}

fn finish(segment: Open) -> Result<SegmentRecording, CsvError> {
    let s = segment.spec;
    let line = segment.first_line;
    if segment.samples.len() < 2 {
        return Err(CsvError::at(
            line,
            None,
            format!(
                "segment {} has {} sample(s), need at least 2",
                s.id,
                segment.samples.len()
            ),
        ));
    }
    let with = segment.temperatures.iter().filter(|t| t.is_some()).count();
    let temperature_v = if with == segment.temperatures.len() {
        segment.temperatures.iter().flatten().copied().collect()
    } else if with == 0 {
        Vec::new()
    } else {
        return Err(CsvError::at(
            line,
            Some(COLUMNS),
            format!(
                "segment {} has temperatures on {with} of its {} rows (every row or none)",
                s.id,
                segment.temperatures.len()
            ),
        ));
    };
    let down = Vector3::from(s.down);
    let north = Vector3::from(s.north);
    let c =
        SegmentSpec::orientation_from_down_north(&down, &north, s.id as usize).map_err(|e| {
            let message = e.to_string();
            let column = if message.contains("down") { 2 } else { 5 };
            CsvError::at(line, Some(column), message)
        })?;
    Ok(SegmentRecording {
        spec: SegmentSpec {
            id: s.id,
            use_: s.use_,
            c_block_from_ned: c,
            table_rate_block_rad_per_s: Vector3::from(s.rate),
        },
        samples: segment.samples,
        temperature_v,
    })
}
