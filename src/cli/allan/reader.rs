//! The CSV reader of `strapcal allan`: the header, then the requested columns' samples
//! straight into their cumulative sums.
//!
//! Rows are read with the `csv` crate as byte records (no allocation per row, no decoding of
//! cells that are not used); only the requested columns' cells are parsed
//! ([`parse_finite`]: a fast exact float parser, the same values and accepted texts as the
//! standard one). Each row is still checked as before: valid UTF-8, as many cells as the
//! header, every requested cell a finite number, and errors name the row (the file's line)
//! and the column. Only the sums are kept, one f64 per sample of a requested column.
//!
//! A file of more than [`SPLIT_MIN`] bytes is read by two threads: the data rows are cut at
//! the first line end after the middle, the first thread reads the first half into the sums
//! while the second reads the second half into a plain vector of samples, which is then
//! appended to the sums (the same arithmetic, in order, so the same sums bit for bit) while
//! it is freed ([`SumsBuilder::append_samples`]). The cut is a record boundary only if no
//! quoted field spans it; a quote character anywhere in the first half's bytes therefore
//! makes the reader fall back to one thread from the start, so quoting stays RFC 4180
//! whatever the file holds. Errors name the same row as the one-thread read: the first
//! half's errors come first, the second half's lines are offset by the first half's.

use std::cell::Cell;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use rayon::prelude::*;
use strapcal_procedures::allan::SumsBuilder;

use super::AllanInput;
use crate::csv_input::{csv_byte_reader, error_line, is_blank, parse_finite, skip_bom, trim_cell};

/// Smallest data part (bytes) that is split between two threads.
pub const SPLIT_MIN: u64 = 1 << 22;

/// Rows between two looks at the stop flag.
const STOP_EVERY: u32 = 1 << 14;

/// The columns of the recording: their names and the ones analysed.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Column names from the header, or "1", "2", … without one.
    pub names: Vec<String>,
    /// Indices of the requested columns (all of them without `--column`).
    pub wanted: Vec<usize>,
}

/// The requested columns as read.
#[derive(Debug)]
pub struct Columns {
    /// The sums of each requested column, in `Layout::wanted` order.
    pub builders: Vec<SumsBuilder>,
    /// The largest |sample| of each (for the overflow message).
    pub largest: Vec<f64>,
    /// Threads that read the rows (1 or 2).
    pub threads: usize,
    /// Time spent appending the second half's samples to the sums.
    pub append: Duration,
}

/// A bad row: its line (1-based, within the part read) and what is wrong, worded to follow
/// "row N".
#[derive(Debug)]
struct RowError {
    line: u64,
    what: String,
}

impl RowError {
    /// The error, its line moved by `offset` lines (the part started on line offset + 1).
    fn into_error(self, offset: u64) -> anyhow::Error {
        anyhow!("row {}{}", self.line + offset, self.what)
    }
}

/// The names and the requested columns from the first record `first` (on line `line`).
fn layout(first: &csv::ByteRecord, line: u64, options: &AllanInput<'_>) -> anyhow::Result<Layout> {
    if let Some(what) = utf8_problem(first) {
        bail!("row {line}{what}");
    }
    let names = column_names(first, line, options.no_header)?;
    let wanted = match options.column {
        Some(name) => match names.iter().position(|n| n == name) {
            Some(i) => vec![i],
            None => bail!("no column {name:?} (columns: {})", names.join(", ")),
        },
        None => (0..names.len()).collect(),
    };
    Ok(Layout { names, wanted })
}

/// The column names of the first row `record`: the header (checked: no empty or duplicate
/// name, not all numbers), or with `no_header` "1", "2", ….
fn column_names(
    record: &csv::ByteRecord,
    row: u64,
    no_header: bool,
) -> anyhow::Result<Vec<String>> {
    if no_header {
        return Ok((1..=record.len()).map(|i| i.to_string()).collect());
    }
    let names: Vec<String> = record.iter().map(|c| trim_cell(c).into_owned()).collect();
    if names.iter().all(|n| n.parse::<f64>().is_ok()) {
        bail!(
            "row {row} is not a header: every cell is a number ({}); add a header row naming \
             the columns, or pass --no-header (columns are then named 1, 2, …)",
            names.join(",")
        );
    }
    if let Some(i) = names.iter().position(String::is_empty) {
        bail!("row {row} (header): column {} has an empty name", i + 1);
    }
    for (j, name) in names.iter().enumerate() {
        if let Some(i) = names[..j].iter().position(|n| n == name) {
            bail!(
                "row {row} (header): duplicate column name {name:?} (columns {} and {})",
                i + 1,
                j + 1
            );
        }
    }
    Ok(names)
}

/// What is wrong with `record`'s text, if it is not UTF-8 (worded to follow "row N").
fn utf8_problem(record: &csv::ByteRecord) -> Option<String> {
    if record.as_slice().is_ascii() || std::str::from_utf8(record.as_slice()).is_ok() {
        return None;
    }
    let cell = record
        .iter()
        .position(|c| std::str::from_utf8(c).is_err())
        .map_or(0, |i| i + 1);
    Some(format!(": cannot read: invalid UTF-8 in cell {cell}"))
}

/// What a [`Watch`] saw in the bytes read so far.
#[derive(Debug, Default)]
struct Seen {
    /// A double quote (a quoted field may start).
    quote: Cell<bool>,
    /// A byte ≥ 0x80 (the rows from there on are checked for UTF-8 one by one).
    non_ascii: Cell<bool>,
}

/// A reader that notes in `seen` what went through it: one vectorised pass over each
/// buffer the csv crate fills, instead of a UTF-8 check per row.
struct Watch<'a, R> {
    inner: R,
    seen: &'a Seen,
}

impl<R: Read> Read for Watch<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let (mut quote, mut high) = (0u8, 0u8);
        for &b in &buf[..n] {
            quote |= u8::from(b == b'"');
            high |= b;
        }
        if quote != 0 {
            self.seen.quote.set(true);
        }
        if high >= 0x80 {
            self.seen.non_ascii.set(true);
        }
        Ok(n)
    }
}

/// A csv reader over `inner`, watched by `seen`.
fn watched<R: Read>(inner: R, seen: &Seen) -> csv::Reader<Watch<'_, R>> {
    csv_byte_reader(Watch { inner, seen })
}

/// Checks one data row and hands its requested cells to `put` (column index in `wanted`,
/// sample); a line of blanks is skipped. Errors are worded to follow "row N". `utf8`: the
/// row may hold bytes ≥ 0x80 and is checked.
#[inline]
fn data_row(
    record: &csv::ByteRecord,
    utf8: bool,
    layout: &Layout,
    largest: &mut [f64],
    put: &mut impl FnMut(usize, f64) -> anyhow::Result<()>,
) -> Result<(), String> {
    if utf8 && let Some(what) = utf8_problem(record) {
        return Err(what);
    }
    let blank = || record.len() == 1 && is_blank(&record[0]);
    if record.len() != layout.names.len() {
        if blank() {
            return Ok(());
        }
        return Err(format!(
            " has {} cells, the header has {}",
            record.len(),
            layout.names.len()
        ));
    }
    for (k, (&col, big)) in layout.wanted.iter().zip(largest).enumerate() {
        let cell = &record[col];
        let Some(value) = parse_finite(cell) else {
            // A one-column file's line of blanks: nothing was put yet.
            if blank() {
                return Ok(());
            }
            return Err(format!(
                ", column {:?}: {:?} is not a finite number",
                layout.names[col],
                trim_cell(cell)
            ));
        };
        *big = big.max(value.abs());
        put(k, value).map_err(|e| format!(", column {:?}: {e}", layout.names[col]))?;
    }
    Ok(())
}

/// Reads the data rows of `csv` (watched by `seen`) to its end, or until `stop` is set or
/// (with `stop_at_quote`) a quote was seen, `first` (a data row already read) before them;
/// returns the line the reader ended on. Lines are the reader's.
fn data_rows<R: Read>(
    csv: &mut csv::Reader<R>,
    seen: &Seen,
    first: Option<&csv::ByteRecord>,
    layout: &Layout,
    largest: &mut [f64],
    (stop, stop_at_quote): (Option<&AtomicBool>, bool),
    mut put: impl FnMut(usize, f64) -> anyhow::Result<()>,
) -> Result<u64, RowError> {
    let line_of =
        |record: &csv::ByteRecord, last: u64| record.position().map_or(last + 1, |p| p.line());
    let mut line = 1;
    if let Some(record) = first {
        line = line_of(record, 0);
        data_row(record, true, layout, largest, &mut put)
            .map_err(|what| RowError { line, what })?;
    }
    let mut record = csv::ByteRecord::new();
    let mut countdown = STOP_EVERY;
    loop {
        match csv.read_byte_record(&mut record) {
            Ok(true) => {}
            Ok(false) => return Ok(csv.position().line()),
            Err(e) => {
                return Err(RowError {
                    line: error_line(&e).unwrap_or(line + 1),
                    what: format!(": cannot read: {e}"),
                });
            }
        }
        let utf8 = seen.non_ascii.get();
        if let Err(what) = data_row(&record, utf8, layout, largest, &mut put) {
            line = line_of(&record, line);
            return Err(RowError { line, what });
        }
        countdown -= 1;
        if countdown == 0 {
            countdown = STOP_EVERY;
            if stop.is_some_and(|s| s.load(Ordering::Relaxed))
                || (stop_at_quote && seen.quote.get())
            {
                return Ok(csv.position().line());
            }
        }
    }
}

/// One builder per requested column.
fn builders(layout: &Layout, rate_hz: f64) -> anyhow::Result<Vec<SumsBuilder>> {
    layout
        .wanted
        .iter()
        .map(|&i| SumsBuilder::new(rate_hz, i).map_err(Into::into))
        .collect()
}

/// Reads a recording from `reader` on one thread.
pub fn read_reader<R: BufRead>(
    mut reader: R,
    options: &AllanInput<'_>,
) -> anyhow::Result<(Layout, Columns)> {
    skip_bom(&mut reader).context("reading row 1")?;
    let seen = Seen::default();
    let mut csv = watched(reader, &seen);
    let (layout, first) = header(&mut csv, options)?;
    let mut builders = builders(&layout, options.rate_hz)?;
    let mut largest = vec![0.0; layout.wanted.len()];
    let first = options.no_header.then_some(&first);
    let push = |k: usize, y| builders[k].push(y).map_err(Into::into);
    data_rows(
        &mut csv,
        &seen,
        first,
        &layout,
        &mut largest,
        (None, false),
        push,
    )
    .map_err(|e| e.into_error(0))?;
    let columns = Columns {
        builders,
        largest,
        threads: 1,
        append: Duration::ZERO,
    };
    Ok((layout, columns))
}

/// The first record of `csv` and the layout it gives.
fn header<R: Read>(
    csv: &mut csv::Reader<R>,
    options: &AllanInput<'_>,
) -> anyhow::Result<(Layout, csv::ByteRecord)> {
    let mut first = csv::ByteRecord::new();
    match csv.read_byte_record(&mut first) {
        Ok(true) => {}
        Ok(false) => bail!("empty file (expected a header row)"),
        Err(e) => bail!("row {}: cannot read: {e}", error_line(&e).unwrap_or(1)),
    }
    let line = first.position().map_or(1, |p| p.line());
    Ok((layout(&first, line, options)?, first))
}

/// `path` opened at byte `at`.
fn open_at(path: &Path, at: u64) -> anyhow::Result<File> {
    let mut file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    file.seek(SeekFrom::Start(at))?;
    Ok(file)
}

/// The first byte after the first line end at or after `from`, if it is before `end`.
fn cut_after(path: &Path, from: u64, end: u64) -> anyhow::Result<Option<u64>> {
    let mut file = open_at(path, from)?.take(end - from);
    let mut buf = vec![0u8; 1 << 16];
    let mut at = from;
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            return Ok(None);
        }
        if let Some(i) = buf[..n].iter().position(|&b| b == b'\n') {
            let cut = at + i as u64 + 1;
            return Ok((cut < end).then_some(cut));
        }
        at += n as u64;
    }
}

/// Reads the recording in `file`, opened from `path` (on two threads if it is large; see
/// the module documentation). Errors name the row and column, not the file.
pub fn read_file(
    path: &Path,
    file: File,
    options: &AllanInput<'_>,
) -> anyhow::Result<(Layout, Columns)> {
    let end = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut buffered = BufReader::new(file);
    let bom = skip_bom(&mut buffered).context("reading row 1")? as u64;
    let mut csv = csv_byte_reader(buffered);
    let (layout, _) = header(&mut csv, options)?;
    // The data start at the first record without a header, after it with one.
    let (start, start_line) = if options.no_header {
        (bom, 1)
    } else {
        (bom + csv.position().byte(), csv.position().line())
    };
    drop(csv);
    let offset = start_line - 1;
    let cut = if end.saturating_sub(start) >= SPLIT_MIN {
        cut_after(path, start + (end - start) / 2, end)?
    } else {
        None
    };
    if let Some(cut) = cut
        && let Some(columns) = read_halves(path, options, &layout, (start, cut), offset)?
    {
        return Ok((layout, columns));
    }
    let mut builders = builders(&layout, options.rate_hz)?;
    let mut largest = vec![0.0; layout.wanted.len()];
    let seen = Seen::default();
    let mut csv = watched(open_at(path, start)?, &seen);
    let push = |k: usize, y| builders[k].push(y).map_err(Into::into);
    data_rows(
        &mut csv,
        &seen,
        None,
        &layout,
        &mut largest,
        (None, false),
        push,
    )
    .map_err(|e| e.into_error(offset))?;
    let columns = Columns {
        builders,
        largest,
        threads: 1,
        append: Duration::ZERO,
    };
    Ok((layout, columns))
}

/// Reads the data rows [start, cut) and [cut, end of file) of `path` on two threads;
/// `None` if a quote in the first part makes the cut unsafe (then nothing was kept).
/// `offset`: lines before `start`.
fn read_halves(
    path: &Path,
    options: &AllanInput<'_>,
    layout: &Layout,
    (start, cut): (u64, u64),
    offset: u64,
) -> anyhow::Result<Option<Columns>> {
    let stop = AtomicBool::new(false);
    let wanted = layout.wanted.len();
    let (first, second) = rayon::join(
        || -> anyhow::Result<_> {
            let mut builders = builders(layout, options.rate_hz)?;
            let mut largest = vec![0.0; wanted];
            let seen = Seen::default();
            let mut csv = watched(open_at(path, start)?.take(cut - start), &seen);
            let push = |k: usize, y| builders[k].push(y).map_err(Into::into);
            let rows = data_rows(
                &mut csv,
                &seen,
                None,
                layout,
                &mut largest,
                (None, true),
                push,
            );
            let quoted = seen.quote.get();
            if rows.is_err() || quoted {
                stop.store(true, Ordering::Relaxed);
            }
            Ok((builders, largest, rows, quoted))
        },
        || -> anyhow::Result<_> {
            let mut samples: Vec<Vec<f64>> = vec![Vec::new(); wanted];
            let mut largest = vec![0.0; wanted];
            let seen = Seen::default();
            let mut csv = watched(open_at(path, cut)?, &seen);
            let put = |k: usize, y| {
                samples[k].push(y);
                Ok(())
            };
            let rows = data_rows(
                &mut csv,
                &seen,
                None,
                layout,
                &mut largest,
                (Some(&stop), false),
                put,
            );
            Ok((samples, largest, rows))
        },
    );
    let (mut builders, mut largest, rows, quoted) = first?;
    if quoted {
        return Ok(None);
    }
    let lines = rows.map_err(|e| e.into_error(offset))?;
    let (samples, largest_2, rows_2) = second?;
    // The second part starts on the line the first ended on.
    rows_2.map_err(|e| e.into_error(offset + lines - 1))?;
    let started = Instant::now();
    builders
        .par_iter_mut()
        .zip(samples)
        .try_for_each(|(builder, samples)| builder.append_samples(samples))?;
    for (big, other) in largest.iter_mut().zip(largest_2) {
        *big = big.max(other);
    }
    Ok(Some(Columns {
        builders,
        largest,
        threads: 2,
        append: started.elapsed(),
    }))
}
