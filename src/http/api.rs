//! JSON API handlers: thin wrappers around [`Store`](crate::storage::Store) reads.

use axum::Json;
use axum::extract::State;
use axum::http::{Method, Uri};

use super::extract::{RunIdParam, SerialParam};
use super::{AppError, AppState};
use crate::storage::{CoefficientsView, DeviceSummary, RunDetail, RunSummary};

/// `GET /api/devices`
pub(super) async fn devices(
    State(state): State<AppState>,
) -> Result<Json<Vec<DeviceSummary>>, AppError> {
    Ok(Json(state.store.devices().await?))
}

/// `GET /api/devices/{serial}/coefficients`
pub(super) async fn coefficients(
    State(state): State<AppState>,
    SerialParam(serial): SerialParam,
) -> Result<Json<CoefficientsView>, AppError> {
    match state.store.current_coefficients(&serial).await? {
        Some(view) => Ok(Json(view)),
        None if state.store.device_exists(&serial).await? => Err(AppError::NotFound(format!(
            "device {serial} has no current coefficients (no passed calibration run yet)"
        ))),
        None => Err(unknown_device(&serial)),
    }
}

/// `GET /api/devices/{serial}/runs`
pub(super) async fn runs(
    State(state): State<AppState>,
    SerialParam(serial): SerialParam,
) -> Result<Json<Vec<RunSummary>>, AppError> {
    if !state.store.device_exists(&serial).await? {
        return Err(unknown_device(&serial));
    }
    Ok(Json(state.store.history(&serial).await?))
}

/// `GET /api/runs/{id}`
pub(super) async fn run(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Json<RunDetail>, AppError> {
    state
        .store
        .run_detail(run_id)
        .await?
        .map(Json)
        .ok_or_else(|| AppError::NotFound(format!("no run with id {run_id}")))
}

/// Any other route.
pub(super) async fn no_route(method: Method, uri: Uri) -> AppError {
    AppError::NotFound(format!("no route for {method} {}", uri.path()))
}

/// The 404 for a serial the station has never seen.
pub(super) fn unknown_device(serial: &strapcal_drivers::SerialNumber) -> AppError {
    AppError::NotFound(format!("no device with serial {serial}"))
}
