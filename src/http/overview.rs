//! The station overview (`GET /`: status, a serial search, the most recent runs) and the
//! device list (`GET /devices?q=&after=&limit=`), both from templates and both doing work
//! bounded by their page size, not by the number of devices.

use axum::extract::State;
use axum::response::Html;
use serde_json::json;

use super::api::{device_query, next_href};
use super::extract::ListParams;
use super::{AppError, AppState};

/// Runs listed on the overview.
const RECENT_RUNS: usize = 20;

/// `GET /`
pub(super) async fn index(State(state): State<AppState>) -> Result<Html<String>, AppError> {
    let status = state.store.station_status().await?;
    let runs = state.store.recent_runs(RECENT_RUNS).await?;
    let html = state
        .templates
        .render("index.html", json!({ "status": status, "runs": runs }))?;
    Ok(Html(html))
}

/// `GET /devices?q=&after=&limit=`
pub(super) async fn devices(
    State(state): State<AppState>,
    params: ListParams,
) -> Result<Html<String>, AppError> {
    let page = state.store.devices_page(&device_query(&params)).await?;
    let next = page
        .next
        .as_deref()
        .map(|next| next_href("/devices", &params, next));
    let html = state.templates.render(
        "devices.html",
        json!({
            "q": params.q,
            "after": params.after,
            "limit": params.limit,
            "devices": page.devices,
            "next": next,
        }),
    )?;
    Ok(Html(html))
}
