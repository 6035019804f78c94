//! The `#` lines before the header of the sensor CSV: free-text comments and strict
//! `# key = value` metadata (`docs/sensor-csv.md`).
//!
//! A comment that contains `=` is a metadata line: its key must be one of [`KEYS`] and given
//! once, its value must parse. A comment that starts with a single word and a colon
//! (`# latitude_deg: 45`) is a malformed metadata line. Both are errors naming the line and
//! the key, because a silently ignored key means the default is used instead (a mistyped
//! `# gravity = 9.81` moved every accelerometer scale factor by −448 ppm).

use std::io::BufRead;

use super::{CsvError, CsvMetadata};

/// The metadata keys, in the order the writer writes them.
pub const KEYS: [&str; 10] = [
    "serial",
    "run_id",
    "latitude_deg",
    "height_m",
    "gravity_mps2",
    "sample_rate_hz",
    "dwell_samples",
    "table_rate_u_ppm",
    "temperature_v_per_c",
    "temperature_offset_v",
];

/// Reads the leading `#` lines of `reader` into `meta`; returns how many lines it read.
pub(super) fn read_preamble<R: BufRead>(
    reader: &mut R,
    meta: &mut CsvMetadata,
) -> Result<usize, CsvError> {
    let mut lines = 0;
    let mut seen: Vec<(&'static str, usize)> = Vec::new();
    let mut bytes = Vec::new();
    loop {
        let line = lines + 1;
        let starts_comment = reader
            .fill_buf()
            .map_err(|source| CsvError::Io { line, source })?
            .first()
            == Some(&b'#');
        if !starts_comment {
            return Ok(lines);
        }
        bytes.clear();
        reader
            .read_until(b'\n', &mut bytes)
            .map_err(|source| CsvError::Io { line, source })?;
        lines = line;
        let text = std::str::from_utf8(&bytes)
            .map_err(|e| CsvError::at(line, None, format!("invalid UTF-8: {e}")))?;
        let comment = text[1..].trim_end_matches(['\n', '\r']);
        read_metadata(comment, line, meta, &mut seen)?;
    }
}

/// One comment line (without its `#`).
fn read_metadata(
    comment: &str,
    line: usize,
    meta: &mut CsvMetadata,
    seen: &mut Vec<(&'static str, usize)>,
) -> Result<(), CsvError> {
    let Some((key, value)) = comment.split_once('=') else {
        if let Some((word, _)) = comment.trim_start().split_once(':')
            && is_identifier(word.trim_end())
        {
            return Err(CsvError::at(
                line,
                None,
                format!(
                    "malformed metadata line {:?}: write `# key = value` (keys: {})",
                    comment.trim(),
                    KEYS.join(", ")
                ),
            ));
        }
        return Ok(());
    };
    let (key, value) = (key.trim(), value.trim());
    let Some(key) = KEYS.iter().copied().find(|k| *k == key) else {
        return Err(CsvError::at(
            line,
            None,
            format!(
                "unknown metadata key {key:?} (known keys: {}; a comment must not contain `=`)",
                KEYS.join(", ")
            ),
        ));
    };
    if let Some((_, first)) = seen.iter().find(|(k, _)| *k == key) {
        return Err(CsvError::at(
            line,
            None,
            format!("metadata key {key} given again (first on line {first})"),
        ));
    }
    seen.push((key, line));
    if value.is_empty() {
        return Err(CsvError::at(
            line,
            None,
            format!("metadata {key} has no value"),
        ));
    }
    let number = || -> Result<f64, CsvError> {
        value
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                CsvError::at(
                    line,
                    None,
                    format!("metadata {key} = {value:?} is not a finite number"),
                )
            })
    };
    match key {
        "serial" => {
            let serial = strapcal_drivers::SerialNumber::parse(value).map_err(|e| {
                CsvError::at(
                    line,
                    None,
                    format!("metadata serial = {value:?} is not a serial number: {e}"),
                )
            })?;
            meta.serial = Some(serial.to_string());
        }
        "run_id" => {
            meta.run_id = Some(value.parse().map_err(|_| {
                CsvError::at(
                    line,
                    None,
                    format!("metadata run_id = {value:?} is not an integer"),
                )
            })?)
        }
        "latitude_deg" => meta.latitude_deg = Some(number()?),
        "height_m" => meta.height_m = Some(number()?),
        "gravity_mps2" => meta.gravity_mps2 = Some(number()?),
        "sample_rate_hz" => {
            meta.sample_rate_hz = Some(number()?.max(0.0)).filter(|&r| r > 0.0);
            if meta.sample_rate_hz.is_none() {
                return Err(CsvError::at(
                    line,
                    None,
                    format!("metadata sample_rate_hz = {value:?} must be > 0"),
                ));
            }
        }
        "dwell_samples" => {
            meta.dwell_samples = Some(value.parse().ok().filter(|&n: &u64| n >= 2).ok_or_else(
                || {
                    CsvError::at(
                        line,
                        None,
                        format!("metadata dwell_samples = {value:?} is not an integer ≥ 2"),
                    )
                },
            )?)
        }
        "temperature_v_per_c" => {
            meta.temperature_v_per_c = Some(number()?).filter(|&v| v != 0.0);
            if meta.temperature_v_per_c.is_none() {
                return Err(CsvError::at(
                    line,
                    None,
                    format!("metadata temperature_v_per_c = {value:?} must not be 0"),
                ));
            }
        }
        "temperature_offset_v" => meta.temperature_offset_v = Some(number()?),
        _ => meta.table_rate_u_ppm = Some(number()?),
    }
    Ok(())
}

fn is_identifier(word: &str) -> bool {
    let mut chars = word.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}
