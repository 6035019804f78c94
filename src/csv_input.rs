//! Small helpers shared by the CSV readers ([`crate::sensor_csv`], [`crate::cli::allan`]).
//!
//! The `csv` crate does not strip a UTF-8 byte-order mark; spreadsheet programs write one,
//! and without this it would become part of the first cell (a column name "\u{feff}ax").
//!
//! The fast path of `strapcal allan` reads byte records ([`csv_byte_reader`]: no per-row
//! allocation, no UTF-8 decoding of cells it does not use) and parses its cells with
//! [`parse_finite`], which accepts exactly what trimming with `str::trim` and parsing with
//! `str::parse::<f64>` accepts (a fast exact parser first, the standard one as fallback).

use std::borrow::Cow;
use std::io::BufRead;

/// The UTF-8 byte-order mark.
const BOM: &[u8] = b"\xef\xbb\xbf";

/// Consumes a leading UTF-8 byte-order mark of `reader`, if there is one; returns the
/// number of bytes skipped (0 or 3).
pub fn skip_bom<R: BufRead>(reader: &mut R) -> std::io::Result<usize> {
    let buf = reader.fill_buf()?;
    if buf.starts_with(BOM) {
        reader.consume(BOM.len());
        return Ok(BOM.len());
    }
    Ok(0)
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

/// Read buffer of [`csv_byte_reader`] (the csv crate's default is 8 KiB).
const BYTE_READER_BUFFER: usize = 1 << 16;

/// Like [`csv_reader`] but without trimming (the csv crate trims a byte record by building a
/// new one, an allocation per row): the caller trims the cells it reads ([`trim_cell`]).
pub fn csv_byte_reader<R: std::io::Read>(reader: R) -> csv::Reader<R> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::None)
        .comment(None)
        .buffer_capacity(BYTE_READER_BUFFER)
        .from_reader(reader)
}

/// `cell` as [`csv_reader`] would give it: trimmed of Unicode white space (`str::trim`);
/// invalid UTF-8 is replaced (callers check the row first).
pub fn trim_cell(cell: &[u8]) -> Cow<'_, str> {
    match String::from_utf8_lossy(cell.trim_ascii()) {
        Cow::Borrowed(text) => Cow::Borrowed(text.trim()),
        Cow::Owned(text) => Cow::Owned(text.trim().to_owned()),
    }
}

/// Whether `cell` is empty once trimmed (a line of blanks is one such cell).
pub fn is_blank(cell: &[u8]) -> bool {
    let ascii = cell.trim_ascii();
    ascii.is_empty() || (!ascii.is_ascii() && trim_cell(ascii).is_empty())
}

/// The finite number in `cell` (white space around it allowed), or `None`: the same values
/// and the same accepted texts as `str::trim` then `str::parse::<f64>`, finite.
///
/// `fast_float2` (Eisel–Lemire, exact) parses the ASCII-trimmed bytes; it accepts a subset of
/// what the standard parser does (checked in the tests), so a text it refuses goes to
/// `str::parse`, which decides.
///
/// ```
/// use strapcal::csv_input::parse_finite;
/// assert_eq!(parse_finite(b" 1.5e-3 "), Some(1.5e-3));
/// assert_eq!(parse_finite("\u{a0}2".as_bytes()), Some(2.0)); // Unicode white space
/// assert_eq!(parse_finite(b"inf"), None);
/// assert_eq!(parse_finite(b"1e"), None);
/// ```
#[inline]
pub fn parse_finite(cell: &[u8]) -> Option<f64> {
    let ascii = cell.trim_ascii();
    match fast_float2::parse::<f64, _>(ascii) {
        Ok(value) if value.is_finite() => Some(value),
        _ => parse_slow(ascii),
    }
}

/// The standard parser's verdict on `cell` (see [`parse_finite`]).
#[cold]
fn parse_slow(cell: &[u8]) -> Option<f64> {
    std::str::from_utf8(cell)
        .ok()?
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The standard library's verdict, as the Allan reader had it before byte records.
    fn standard(cell: &str) -> Option<f64> {
        cell.trim().parse::<f64>().ok().filter(|v| v.is_finite())
    }

    #[test]
    fn parse_finite_agrees_with_the_standard_parser() {
        let fixed = [
            "1",
            "-1",
            "+1",
            "1.",
            ".5",
            "-.5",
            "+.5e3",
            "1e5",
            "1E5",
            "1e+5",
            "1e-5",
            "1e",
            "1e+",
            "e5",
            ".",
            "+",
            "-",
            "",
            " ",
            "inf",
            "-inf",
            "+inf",
            "INF",
            "infinity",
            "Infinity",
            "nan",
            "NaN",
            "-nan",
            "1_0",
            "0x10",
            "1,5",
            "1.5.5",
            "١",
            "1 2",
            "\u{a0}3\u{a0}",
            "\u{2003}4",
            "\t5\r",
            "1e400",
            "-1e400",
            "1e-400",
            "4.9e-324",
            "2.2250738585072014e-308",
            "179769313486231570000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "0.1000000000000000055511151231257827021181583404541015625",
            "9007199254740993",
            "00012",
            "-0",
            "1.7976931348623157e308",
            "1.8e308",
        ];
        for cell in fixed {
            assert_eq!(
                parse_finite(cell.as_bytes()).map(f64::to_bits),
                standard(cell).map(f64::to_bits),
                "{cell:?}"
            );
        }
        // Random texts over the characters a number is made of (a deterministic LCG).
        const ALPHABET: &[u8] = b"0123456789.eE+-infaINFA \t";
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..200_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let len = (state >> 59) as usize;
            let cell: String = (0..len)
                .map(|i| {
                    let r = state.rotate_left(7 * i as u32 + 3) >> 40;
                    ALPHABET[r as usize % ALPHABET.len()] as char
                })
                .collect();
            assert_eq!(
                parse_finite(cell.as_bytes()).map(f64::to_bits),
                standard(&cell).map(f64::to_bits),
                "{cell:?}"
            );
        }
    }

    #[test]
    fn blank_and_trimmed_cells() {
        assert!(is_blank(b""));
        assert!(is_blank(b" \t "));
        assert!(is_blank("\u{a0}".as_bytes()));
        assert!(!is_blank(b" x "));
        assert_eq!(trim_cell(" oops\u{a0}".as_bytes()), "oops");
    }
}
