//! `GET /api/devices/{serial}/thermal?temperature_c=T`: a device's parameters at one
//! temperature, with their uncertainties, from its current thermal set (the JSON of
//! `strapcal compensate --format json`).

use axum::Json;
use axum::extract::{Query, State};

use super::extract::SerialParam;
use super::{AppError, AppState};
use crate::storage::CompensationView;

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
        return Err(AppError::NotFound(format!(
            "device {stored} has no thermal set (no passed `thermal` run)"
        )));
    };
    record.set.compensate(temperature_c).map(Json).map_err(|e| {
        AppError::BadRequest(format!(
            "device {stored}, thermal set of run {}: {e}",
            record.run_id
        ))
    })
}
