//! A device's current thermal set over HTTP: `GET /api/devices/{serial}/thermal?temperature_c=T`,
//! its parameters at one temperature with their uncertainties (the JSON of
//! `strapcal compensate --format json`); `GET /devices/{serial}/thermal/{group}/{index}.svg`,
//! one parameter against temperature ([`super::thermal_plot`]); and the device page's
//! "Thermal model" section listing those plots by group.

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::response::Response;
use serde::Serialize;
use strapcal_drivers::SerialNumber;

use super::api::unknown_device;
use super::extract::SerialParam;
use super::run_page::svg_response;
use super::thermal_plot::{HEIGHT, WIDTH, shown, thermal_svg};
use super::{AppError, AppState};
use crate::storage::{CompensationView, ThermalGroupView, ThermalSetRecord, ThermalSetView};

/// The groups of a thermal set as named in URLs, with their headings on the device page.
const GROUPS: [(&str, &str); 3] = [
    ("accelerometer", "Accelerometers"),
    ("gyro", "Gyros"),
    ("channels", "Channels (offset and gain)"),
];

/// Group `id` of `set` (`accelerometer`, `gyro`, `channels`).
fn group<'a>(set: &'a ThermalSetView, id: &str) -> Option<&'a ThermalGroupView> {
    match id {
        "accelerometer" => Some(&set.accelerometer),
        "gyro" => Some(&set.gyro),
        "channels" => Some(&set.channels),
        _ => None,
    }
}

/// The device page's "Thermal model" section.
#[derive(Debug, Serialize)]
pub(super) struct ThermalSection {
    run_id: i64,
    calibrated_at: String,
    t0_c: String,
    range_c: [String; 2],
    width: f64,
    height: f64,
    groups: Vec<ThermalPlotGroup>,
}

#[derive(Debug, Serialize)]
struct ThermalPlotGroup {
    id: &'static str,
    title: &'static str,
    indexed_by: String,
    plots: Vec<ThermalPlotEntry>,
}

#[derive(Debug, Serialize)]
struct ThermalPlotEntry {
    index: usize,
    name: String,
    quantity: String,
    unit: String,
    hysteresis: bool,
}

/// What the device page shows of thermal set `record`: one plot per parameter, by group.
pub(super) fn thermal_section(record: &ThermalSetRecord) -> ThermalSection {
    let set = &record.set;
    let groups = GROUPS
        .iter()
        .filter_map(|&(id, title)| {
            let g = group(set, id)?;
            let plots: Vec<ThermalPlotEntry> = g
                .model
                .parameters
                .iter()
                .enumerate()
                .map(|(index, p)| {
                    let s = shown(id, &p.name, &p.unit);
                    ThermalPlotEntry {
                        index,
                        name: p.name.clone(),
                        quantity: s.quantity,
                        unit: s.unit,
                        hysteresis: p.hysteresis.is_some(),
                    }
                })
                .collect();
            (!plots.is_empty()).then(|| ThermalPlotGroup {
                id,
                title,
                indexed_by: g.indexed_by.clone(),
                plots,
            })
        })
        .collect();
    ThermalSection {
        run_id: record.run_id,
        calibrated_at: record.calibrated_at.clone(),
        t0_c: set.t0_c.to_string(),
        range_c: set.range_c.map(|t| format!("{t:.1}")),
        width: WIDTH,
        height: HEIGHT,
        groups,
    }
}

/// A parameter index in its one spelling: decimal digits, no sign, no leading zero.
fn parse_index(text: &str) -> Option<usize> {
    let canonical = !text.is_empty()
        && text.len() <= 4
        && text.bytes().all(|b| b.is_ascii_digit())
        && (text == "0" || !text.starts_with('0'));
    canonical.then(|| text.parse().ok()).flatten()
}

/// `GET /devices/{serial}/thermal/{group}/{index}.svg`: 400 for a malformed serial or
/// index, 404 for an unknown device or group, a device without a thermal set, or an index
/// past the group's parameters (the message says how many it has).
pub(super) async fn parameter_plot(
    State(state): State<AppState>,
    Path((serial, group_id, file)): Path<(String, String, String)>,
) -> Result<Response, AppError> {
    let serial = SerialNumber::parse(&serial)
        .map_err(|e| AppError::BadRequest(format!("invalid serial in the URL: {e}")))?;
    if !GROUPS.iter().any(|(id, _)| *id == group_id) {
        return Err(AppError::NotFound(format!(
            "no thermal group {group_id:?}: a thermal plot is \
             /devices/{serial}/thermal/GROUP/INDEX.svg with GROUP accelerometer, gyro or channels"
        )));
    }
    let text = file.strip_suffix(".svg").ok_or_else(|| {
        AppError::NotFound(format!(
            "no thermal plot {file:?}: a thermal plot is /devices/{serial}/thermal/{group_id}/INDEX.svg"
        ))
    })?;
    let index = parse_index(text).ok_or_else(|| {
        AppError::BadRequest(format!(
            "invalid parameter index in the URL: {text:?} is not a number 0, 1, 2, … written \
             without sign or leading zeros"
        ))
    })?;
    let stored = state
        .store
        .stored_serial(&serial)
        .await?
        .ok_or_else(|| unknown_device(&serial))?;
    let record = state
        .store
        .current_thermal_set(&stored)
        .await?
        .ok_or_else(|| no_thermal_set(&stored))?;
    let g = group(&record.set, &group_id).expect("a group of GROUPS");
    let Some(parameter) = g.model.parameters.get(index) else {
        return Err(AppError::NotFound(format!(
            "the {group_id} model of device {stored} has {} parameters (indexes 0 to {}), no #{index}",
            g.model.parameters.len(),
            g.model.parameters.len().saturating_sub(1)
        )));
    };
    let s = shown(&group_id, &parameter.name, &parameter.unit);
    let context = format!(
        "{stored} · thermal set of run {} · {group_id} · indexed by {}",
        record.run_id, g.indexed_by
    );
    Ok(svg_response(thermal_svg(
        &context, &g.model, &g.points, index, &s,
    )))
}

fn no_thermal_set(serial: &SerialNumber) -> AppError {
    AppError::NotFound(format!(
        "device {serial} has no thermal set (no passed `thermal` run)"
    ))
}

#[derive(serde::Deserialize)]
pub(super) struct TemperatureQuery {
    temperature_c: Option<String>,
}

/// The parameters at `?temperature_c=`; 400 for a missing or non-numeric temperature or one
/// outside the calibrated range (the message names the range), 404 for an unknown device or
/// one without a thermal set.
pub(super) async fn compensate(
    State(state): State<AppState>,
    SerialParam(serial): SerialParam,
    query: Result<Query<TemperatureQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<CompensationView>, AppError> {
    let Query(query) =
        query.map_err(|e| AppError::BadRequest(format!("invalid query string in the URL: {e}")))?;
    let text = query.temperature_c.ok_or_else(|| {
        AppError::BadRequest("?temperature_c= is missing: the temperature, °C".into())
    })?;
    let temperature_c = text
        .parse::<f64>()
        .ok()
        .filter(|t| t.is_finite())
        .ok_or_else(|| {
            AppError::BadRequest(format!(
                "invalid ?temperature_c={text:?} in the URL: a temperature in °C"
            ))
        })?;
    let Some(stored) = state.store.stored_serial(&serial).await? else {
        return Err(AppError::NotFound(format!(
            "no device with serial {serial}"
        )));
    };
    let Some(record) = state.store.current_thermal_set(&stored).await? else {
        return Err(no_thermal_set(&stored));
    };
    record.set.compensate(temperature_c).map(Json).map_err(|e| {
        AppError::BadRequest(format!(
            "device {stored}, thermal set of run {}: {e}",
            record.run_id
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_index_has_one_spelling() {
        assert_eq!(parse_index("0"), Some(0));
        assert_eq!(parse_index("17"), Some(17));
        for bad in ["", "01", "+1", "-1", "1.0", "x", "99999"] {
            assert_eq!(parse_index(bad), None, "{bad:?}");
        }
    }
}
