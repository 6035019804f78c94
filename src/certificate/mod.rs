//! The calibration certificate of a passed run (issue 12, item 6): what ISO/IEC 17025 §7.8.2
//! and §7.8.4 ask of it, built from the stored run, and the SHA-256 that ties it to the stored
//! coefficient sets. No HTTP here (`crate::http::certificate` serves it), no PDF
//! ([`pdf`] draws it).
//!
//! **The hash.** [`set_document`] is the run's stored sets as one JSON object
//!
//! ```text
//! {"accelerometer": <set>|null, "channel_set_id": <id>|null, "channels": [...],
//!  "format": "strapcal-certificate-sets/1", "gyro": <set>|null, "run_id": <id>,
//!  "serial": "<serial>"}
//! ```
//!
//! where `channels` are the channel set's rows as `GET /api/runs/{id}` serves them
//! (`coefficients.channels`: `index`, `name`, `offset_v`, `offset_u_v`, `gain`, `gain_u`, by
//! index; empty without a channel set), `channel_set_id` is `run.coefficient_set_id`, and
//! `<set>` is a sensor set as the same answer serves it (`accelerometer` / `gyro`: its
//! `run_id`, `calibrated_at` and the stored estimate's fields). [`canonical_json`] writes
//! it with object keys sorted (byte order), no whitespace, strings and numbers as serde_json
//! writes them (the shortest text that reads back to the same f64); the certificate's
//! `sha256` is the lower-case hex SHA-256 of those UTF-8 bytes. Anyone can recompute it from
//! `GET /api/runs/{id}`.

pub mod pdf;
mod sections;
mod text;

pub use sections::format_with_u;
use sections::{RunConfig, checks, conditions, decision_rule, method_text, references};

use serde::Serialize;
use serde_json::{Value, json};

use crate::storage::{RunDetail, RunStatus, SignOff};

/// The identifier of the hashed document's layout (its `format` key).
pub const SET_DOCUMENT_FORMAT: &str = "strapcal-certificate-sets/1";

/// Coverage factor of every expanded uncertainty on the certificate.
pub const COVERAGE_K: f64 = 2.0;

/// Why a run has no certificate.
#[derive(Debug, Clone, PartialEq)]
pub enum NoCertificate {
    /// The run has not passed (running, failed, aborted, interrupted).
    NotPassed {
        /// Its status.
        status: RunStatus,
        /// Its reason, if any.
        reason: Option<String>,
    },
    /// The run passed without producing a coefficient set (a noise characterization).
    NoCoefficients {
        /// Its procedure.
        procedure: String,
    },
}

impl std::fmt::Display for NoCertificate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotPassed { status, reason } => {
                write!(
                    f,
                    "no certificate: the run is {status}; only a passed run has one"
                )?;
                if let Some(reason) = reason {
                    write!(f, " (reason: {reason})")?;
                }
                Ok(())
            }
            Self::NoCoefficients { procedure } => write!(
                f,
                "no certificate: the {procedure} run passed without producing a coefficient set \
                 (a noise characterization is reported by its Allan-deviation page)"
            ),
        }
    }
}

/// What is known of the device besides the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeviceFacts {
    /// Firmware version last reported by the block.
    pub firmware_version: Option<String>,
    /// Ids of the run's sensor sets, `(kind, id)`.
    pub sensor_set_ids: Vec<(String, i64)>,
    /// The device's latest acceptance run, if it came after this run (docs/acceptance.md).
    pub acceptance: Option<crate::storage::AcceptanceView>,
}

/// The certificate, as the HTML page, the PDF and `GET /api/runs/{id}/certificate` show it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Certificate {
    /// "Calibration certificate".
    pub title: String,
    /// Unique identification: `SC-<STATION>-<run id, 6 digits>` ([`certificate_number`]).
    pub number: String,
    /// The laboratory: the station id (the configuration has no laboratory name or address).
    pub laboratory: String,
    /// The station id the run recorded.
    pub station_id: String,
    /// The device calibrated.
    pub device: DeviceBlock,
    /// The method.
    pub method: MethodBlock,
    /// Calibration start and end, and the issue date.
    pub dates: DatesBlock,
    /// Environmental conditions, as recorded (or said not to be).
    pub conditions: Vec<Line>,
    /// Results with expanded uncertainties.
    pub results: Vec<ResultTable>,
    /// The coverage factor k of every U.
    pub coverage_k: f64,
    /// How the values and U are rounded.
    pub rounding: String,
    /// The references the results are traceable to.
    pub references: Vec<ReferenceRow>,
    /// The decision rule behind the verdicts, in words.
    pub decision_rule: String,
    /// The verification results the decision was taken on.
    pub checks: Vec<CheckRow>,
    /// The station software that produced the results.
    pub software_version: String,
    /// The record: run and set ids.
    pub record: RecordBlock,
    /// SHA-256 of the stored sets (module docs).
    pub sha256: String,
    /// How `sha256` is computed, in one sentence.
    pub hash_definition: String,
    /// Who authorized it, or that it is a draft.
    pub authorization: Authorization,
}

/// One labelled line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Line {
    /// The label.
    pub label: String,
    /// The text.
    pub text: String,
}

/// The device section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeviceBlock {
    /// "strapdown inertial sensor block".
    pub description: String,
    /// The block model, if the run's configuration names one.
    pub model: String,
    /// The block's serial.
    pub serial: String,
    /// Firmware version.
    pub firmware: String,
    /// Where the board was connected.
    pub board: String,
    /// Who ran the calibration.
    pub operator: String,
}

/// The method section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodBlock {
    /// The procedure as stored (`channels`, `accel`, `gyro`, `full`).
    pub procedure: String,
    /// The method in words, with its reference.
    pub description: String,
}

/// The dates section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatesBlock {
    /// Run start (RFC 3339 UTC).
    pub started_at: String,
    /// Date of calibration: run end (RFC 3339 UTC).
    pub calibrated_at: String,
    /// Date of issue: the authorization's time; `None` for a draft.
    pub issued_at: Option<String>,
}

/// One table of results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultTable {
    /// What the table holds.
    pub caption: String,
    /// The rows.
    pub rows: Vec<ResultRow>,
}

/// One coefficient with its expanded uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultRow {
    /// The quantity, e.g. `offset ax`, `S_xy`.
    pub quantity: String,
    /// The value, rounded as printed.
    pub value: String,
    /// U = k·u, two significant digits, as printed.
    pub expanded_u: String,
    /// The unit of both.
    pub unit: String,
}

/// One reference the results are traceable to.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceRow {
    /// What it is used for.
    pub quantity: String,
    /// The instrument (or the model that gives the value).
    pub instrument: String,
    /// Its calibration certificate.
    pub certificate: String,
    /// Its value, as recorded.
    pub value: String,
    /// Its standard uncertainty u (k = 1), as recorded.
    pub u: String,
}

/// One verification result with its limits and verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckRow {
    /// Step and quantity, e.g. `verification: zero_error ax`.
    pub quantity: String,
    /// The value.
    pub value: String,
    /// U = k·u.
    pub expanded_u: String,
    /// `[lower, upper]`.
    pub limits: String,
    /// The unit.
    pub unit: String,
    /// `pass`, `marginal` or `fail`.
    pub verdict: String,
}

/// The record section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordBlock {
    /// The run id.
    pub run_id: i64,
    /// The channel coefficient set id, if any.
    pub channel_set_id: Option<i64>,
    /// The sensor set ids, `kind id`.
    pub sensor_sets: Vec<Line>,
}

/// Whether and by whom the certificate is authorized.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Authorization {
    /// `draft`, `authorized` or `invalid` (signed, but the stored sets no longer hash to the
    /// signed value).
    pub state: String,
    /// What the certificate says about it, e.g. `DRAFT — not authorized`.
    pub text: String,
    /// The stored sign-off, if any.
    pub signoff: Option<SignOff>,
}

/// The certificate number of run `run_id` of station `station_id`: `SC-`, the station id
/// upper-cased with every character outside `A-Z 0-9` replaced by `-`, `-`, the run id in at
/// least 6 digits. Unique per station database (run ids are).
pub fn certificate_number(station_id: &str, run_id: i64) -> String {
    let station: String = station_id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_uppercase()
            } else {
                '-'
            }
        })
        .collect();
    format!("SC-{station}-{run_id:06}")
}

/// The document whose canonical JSON is hashed (module docs), from a run's detail.
pub fn set_document(detail: &RunDetail) -> Value {
    let channels = detail
        .coefficients
        .as_ref()
        .map(|c| serde_json::to_value(&c.channels))
        .transpose()
        .ok()
        .flatten()
        .unwrap_or_else(|| json!([]));
    let estimate = |v: Option<Value>| v.unwrap_or(Value::Null);
    json!({
        "format": SET_DOCUMENT_FORMAT,
        "run_id": detail.run.id,
        "serial": detail.run.serial.as_str(),
        "channel_set_id": detail.run.coefficient_set_id,
        "channels": channels,
        "accelerometer": estimate(
            detail.accelerometer.as_ref().and_then(|s| serde_json::to_value(s).ok())
        ),
        "gyro": estimate(detail.gyro.as_ref().and_then(|s| serde_json::to_value(s).ok())),
    })
}

/// `value` as canonical JSON: object keys sorted by their UTF-8 bytes, no whitespace,
/// strings and numbers as serde_json writes them.
pub fn canonical_json(value: &Value) -> String {
    let mut out = String::new();
    write_canonical(value, &mut out);
    out
}

fn write_canonical(value: &Value, out: &mut String) {
    match value {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, key) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(key.clone()).to_string());
                out.push(':');
                write_canonical(&map[key], out);
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(item, out);
            }
            out.push(']');
        }
        other => out.push_str(&other.to_string()),
    }
}

/// The lower-case hex SHA-256 of the canonical JSON of the run's stored sets.
pub fn set_hash(detail: &RunDetail) -> String {
    hex(&crate::auth::sha256(
        canonical_json(&set_document(detail)).as_bytes(),
    ))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The certificate of `detail`'s run, or why it has none. `signoff` is the stored sign-off,
/// if any.
pub fn build(
    detail: &RunDetail,
    device: &DeviceFacts,
    signoff: Option<SignOff>,
) -> Result<Certificate, NoCertificate> {
    let run = &detail.run;
    if run.status != RunStatus::Passed {
        return Err(NoCertificate::NotPassed {
            status: run.status,
            reason: run.reason.clone(),
        });
    }
    let channels = detail
        .coefficients
        .as_ref()
        .map(|c| c.channels.as_slice())
        .unwrap_or(&[]);
    if channels.is_empty() && detail.accelerometer.is_none() && detail.gyro.is_none() {
        return Err(NoCertificate::NoCoefficients {
            procedure: run.procedure.clone(),
        });
    }
    let config = RunConfig::parse(&detail.config_toml);
    let number = certificate_number(&run.station_id, run.id);
    let sha256 = set_hash(detail);
    let mut results = Vec::new();
    if !channels.is_empty() {
        let mut rows = Vec::new();
        for c in channels {
            let (value, u) = format_with_u(c.offset_v * 1e6, COVERAGE_K * c.offset_u_v * 1e6);
            rows.push(row(format!("offset {}", c.name), value, u, "µV"));
            let (value, u) = format_with_u(c.gain, COVERAGE_K * c.gain_u);
            rows.push(row(format!("gain {}", c.name), value, u, "1"));
        }
        results.push(ResultTable {
            caption: "Measurement channels: offset and gain (corrected reading = \
                      (v_nominal − offset) / gain)"
                .into(),
            rows,
        });
    }
    if let Some(set) = &detail.accelerometer {
        let e = &set.estimate;
        results.push(parameter_table(
            &format!(
                "Accelerometer triad ({} model): f = S·a + b, block frame",
                e.model
            ),
            e.parameters
                .iter()
                .map(|p| (&p.name, &p.unit, p.value, p.u)),
        ));
    }
    if let Some(set) = &detail.gyro {
        let e = &set.estimate;
        results.push(parameter_table(
            &format!(
                "Gyro triad (g-sensitivity {}): ω = M·Ω + b + G·a, block frame",
                e.g_sensitivity_model
            ),
            e.parameters
                .iter()
                .map(|p| (&p.name, &p.unit, p.value, p.u)),
        ));
    }
    let authorization = authorization(signoff, &sha256);
    Ok(Certificate {
        title: "Calibration certificate".into(),
        number,
        laboratory: format!(
            "calibration station {} (no laboratory name or address is configured)",
            run.station_id
        ),
        station_id: run.station_id.clone(),
        device: DeviceBlock {
            description: "strapdown inertial sensor block".into(),
            model: config
                .model
                .clone()
                .unwrap_or_else(|| "not recorded".into()),
            serial: run.serial.to_string(),
            firmware: device
                .firmware_version
                .clone()
                .unwrap_or_else(|| "not recorded".into()),
            board: run.board.clone(),
            operator: run.operator.clone(),
        },
        method: MethodBlock {
            procedure: run.procedure.clone(),
            description: method_text(&run.procedure),
        },
        dates: DatesBlock {
            started_at: run.started_at.clone(),
            calibrated_at: run.ended_at.clone().unwrap_or_default(),
            issued_at: authorization.signoff.as_ref().map(|s| s.signed_at.clone()),
        },
        conditions: {
            let mut lines = conditions(&config, detail);
            if let Some(a) = device.acceptance.as_ref().filter(|a| a.run_id > run.id) {
                lines.push(Line {
                    label: "acceptance of the compensated block".into(),
                    text: if a.accepted {
                        format!("accepted by run {} ({})", a.run_id, a.tested_at)
                    } else {
                        format!(
                            "not accepted by run {} ({}): {}",
                            a.run_id,
                            a.tested_at,
                            a.reasons.join("; ")
                        )
                    },
                });
            }
            lines
        },
        results,
        coverage_k: COVERAGE_K,
        rounding: "U = k·u with k = 2 (about 95 % coverage for a normal distribution), \
                   rounded to two significant digits; each value is rounded to the same \
                   decimal place. u is the stored standard uncertainty (GUM)."
            .into(),
        references: references(detail, &config),
        decision_rule: decision_rule(&config),
        checks: checks(detail),
        software_version: run.software_version.clone(),
        record: RecordBlock {
            run_id: run.id,
            channel_set_id: run.coefficient_set_id,
            sensor_sets: device
                .sensor_set_ids
                .iter()
                .map(|(kind, id)| Line {
                    label: format!("{kind} set"),
                    text: id.to_string(),
                })
                .collect(),
        },
        sha256,
        hash_definition: format!(
            "SHA-256 of the canonical JSON (keys sorted, no whitespace) of the stored sets: \
             {{format: {SET_DOCUMENT_FORMAT}, run_id, serial, channel_set_id, channels, \
             accelerometer, gyro}}, recomputable from GET /api/runs/{} (docs/http.md)",
            run.id
        ),
        authorization,
    })
}

fn row(quantity: String, value: String, expanded_u: String, unit: &str) -> ResultRow {
    ResultRow {
        quantity,
        value,
        expanded_u,
        unit: unit.to_owned(),
    }
}

fn parameter_table<'a>(
    caption: &str,
    parameters: impl Iterator<Item = (&'a String, &'a String, f64, f64)>,
) -> ResultTable {
    ResultTable {
        caption: caption.to_owned(),
        rows: parameters
            .map(|(name, unit, value, u)| {
                let (value, u) = format_with_u(value, COVERAGE_K * u);
                row(name.clone(), value, u, unit)
            })
            .collect(),
    }
}

fn authorization(signoff: Option<SignOff>, sha256: &str) -> Authorization {
    match signoff {
        None => Authorization {
            state: "draft".into(),
            text: "DRAFT — not authorized".into(),
            signoff: None,
        },
        Some(s) if s.sha256 == sha256 => Authorization {
            state: "authorized".into(),
            text: format!(
                "Authorized by {} ({}) at {}",
                s.signed_by.strip_prefix("user:").unwrap_or(&s.signed_by),
                s.signed_role,
                utc_text(&s.signed_at)
            ),
            signoff: Some(s),
        },
        Some(s) => Authorization {
            state: "invalid".into(),
            text: format!(
                "INVALID — the stored sets no longer match what {} signed at {} (signed \
                 SHA-256 {})",
                s.signed_by,
                utc_text(&s.signed_at),
                s.sha256
            ),
            signoff: Some(s),
        },
    }
}

/// `2026-12-16T10:24:25.123456Z` → `2026-12-16 10:24:25 UTC`.
pub fn utc_text(rfc3339: &str) -> String {
    let head: String = rfc3339.chars().take(19).collect();
    format!("{} UTC", head.replace('T', " "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_rounded_to_two_digits_of_u() {
        assert_eq!(
            format_with_u(125.0, 3.0),
            ("125.0".to_owned(), "3.0".to_owned())
        );
        assert_eq!(
            format_with_u(1.0000123, 6e-6),
            ("1.0000123".to_owned(), "0.0000060".to_owned())
        );
        assert_eq!(
            format_with_u(0.0123456, 0.000996),
            ("0.0123".to_owned(), "0.0010".to_owned())
        );
        assert_eq!(
            format_with_u(1.2346e-9, 2.3e-11),
            ("123.5e-11".to_owned(), "2.3e-11".to_owned())
        );
        assert_eq!(
            format_with_u(1234.0, 56.0),
            ("1234".to_owned(), "56".to_owned())
        );
        assert_eq!(
            format_with_u(12344.0, 567.0),
            ("12340".to_owned(), "570".to_owned())
        );
    }

    #[test]
    fn canonical_json_sorts_keys_and_has_no_whitespace() {
        let v = json!({"b": [1, 2.5, {"z": null, "a": "x"}], "a": -0.0});
        assert_eq!(
            canonical_json(&v),
            r#"{"a":-0.0,"b":[1,2.5,{"a":"x","z":null}]}"#
        );
    }

    #[test]
    fn a_signoff_of_another_hash_is_invalid() {
        let signoff = SignOff {
            run_id: 1,
            certificate_number: "SC-S-000001".into(),
            signed_by: "user:erin".into(),
            signed_role: "engineer".into(),
            signed_at: "2026-12-16T10:24:25.123456Z".into(),
            sha256: "a".repeat(64),
        };
        let ok = authorization(Some(signoff.clone()), &"a".repeat(64));
        assert_eq!(ok.state, "authorized");
        assert_eq!(
            ok.text,
            "Authorized by erin (engineer) at 2026-12-16 10:24:25 UTC"
        );
        let changed = authorization(Some(signoff), &"b".repeat(64));
        assert_eq!(changed.state, "invalid");
        assert!(changed.text.starts_with("INVALID"), "{}", changed.text);
        assert_eq!(authorization(None, "x").text, "DRAFT — not authorized");
    }

    #[test]
    fn certificate_numbers_are_ascii() {
        assert_eq!(
            certificate_number("line-2 bench/A", 12),
            "SC-LINE-2-BENCH-A-000012"
        );
        assert_eq!(certificate_number("s", 1234567), "SC-S-1234567");
    }
}
