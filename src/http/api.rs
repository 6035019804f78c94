//! JSON API handlers: thin wrappers around [`Store`](crate::storage::Store) reads.

use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, Method, Uri, header};
use axum::response::IntoResponse;

use super::extract::{ListParams, RunIdParam, SerialParam};
use super::{AppError, AppState};
use crate::storage::{CoefficientsView, DevicePage, DeviceQuery, RunDetail, RunSummary};

/// `GET /api/devices?q=&after=&limit=`: one page of devices, with the `next` cursor in the
/// body and as a `Link: <…>; rel="next"` header.
pub(super) async fn devices(
    State(state): State<AppState>,
    params: ListParams,
) -> Result<impl IntoResponse, AppError> {
    let page = state.store.devices_page(&device_query(&params)).await?;
    let mut headers = HeaderMap::new();
    if let Some(next) = &page.next {
        let link = format!(
            "<{}>; rel=\"next\"",
            next_href("/api/devices", &params, next)
        );
        if let Ok(value) = HeaderValue::from_str(&link) {
            headers.insert(header::LINK, value);
        }
    }
    Ok((headers, Json::<DevicePage>(page)))
}

/// The store's query for `params`.
pub(super) fn device_query(params: &ListParams) -> DeviceQuery {
    DeviceQuery {
        prefix: params.q.clone(),
        after: params.after.clone(),
        limit: params.limit,
    }
}

/// The URL of the page after `next` of the list at `path` (serials and prefixes need no
/// percent-encoding: their alphabet is URL-safe).
pub(super) fn next_href(path: &str, params: &ListParams, next: &str) -> String {
    let mut href = format!("{path}?limit={}&after={next}", params.limit);
    if let Some(q) = &params.q {
        href.push_str("&q=");
        href.push_str(q);
    }
    href
}

/// `GET /api/devices/{serial}/coefficients`
pub(super) async fn coefficients(
    State(state): State<AppState>,
    SerialParam(serial): SerialParam,
) -> Result<Json<CoefficientsView>, AppError> {
    match state.store.current_coefficients(&serial).await? {
        Some(view) => Ok(Json(view)),
        None => match state.store.stored_serial(&serial).await? {
            // Asked in another case: answer for the device as stored.
            Some(stored) if stored != serial => {
                match state.store.current_coefficients(&stored).await? {
                    Some(view) => Ok(Json(view)),
                    None => Err(no_coefficients(&stored)),
                }
            }
            Some(stored) => Err(no_coefficients(&stored)),
            None => Err(unknown_device(&serial)),
        },
    }
}

fn no_coefficients(serial: &strapcal_drivers::SerialNumber) -> AppError {
    AppError::NotFound(format!(
        "device {serial} has no current coefficients (no passed calibration run yet)"
    ))
}

/// `GET /api/devices/{serial}/runs`
pub(super) async fn runs(
    State(state): State<AppState>,
    SerialParam(serial): SerialParam,
) -> Result<Json<Vec<RunSummary>>, AppError> {
    let Some(stored) = state.store.stored_serial(&serial).await? else {
        return Err(unknown_device(&serial));
    };
    Ok(Json(state.store.history(&stored).await?))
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

/// A known route asked with a method it does not serve.
pub(super) async fn wrong_method(method: Method, uri: Uri) -> AppError {
    AppError::MethodNotAllowed(format!("{method} is not allowed on {}", uri.path()))
}

/// The 404 for a serial the station has never seen.
pub(super) fn unknown_device(serial: &strapcal_drivers::SerialNumber) -> AppError {
    AppError::NotFound(format!("no device with serial {serial}"))
}
