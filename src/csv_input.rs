//! Small helpers shared by the CSV readers ([`crate::sensor_csv`], [`crate::cli::allan`]).
//!
//! The `csv` crate does not strip a UTF-8 byte-order mark; spreadsheet programs write one,
//! and without this it would become part of the first cell (a column name "\u{feff}ax").

use std::io::BufRead;

/// The UTF-8 byte-order mark.
const BOM: &[u8] = b"\xef\xbb\xbf";

/// Consumes a leading UTF-8 byte-order mark of `reader`, if there is one.
pub fn skip_bom<R: BufRead>(reader: &mut R) -> std::io::Result<()> {
    let buf = reader.fill_buf()?;
    if buf.starts_with(BOM) {
        reader.consume(BOM.len());
    }
    Ok(())
}

/// A `csv` reader over `reader`: no header handling (the callers check the header
/// themselves), rows of any length (checked by the callers, with the line), cells trimmed,
/// no comment character (a `#` line is an error the callers name).
pub fn csv_reader<R: std::io::Read>(reader: R) -> csv::Reader<R> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(None)
        .from_reader(reader)
}

/// The 1-based line of `error`'s position, if it has one.
pub fn error_line(error: &csv::Error) -> Option<u64> {
    match error.kind() {
        csv::ErrorKind::Utf8 { pos: Some(pos), .. } => Some(pos.line()),
        csv::ErrorKind::UnequalLengths { pos: Some(pos), .. } => Some(pos.line()),
        csv::ErrorKind::Deserialize { pos: Some(pos), .. } => Some(pos.line()),
        _ => None,
    }
}
