//! Noise runs over HTTP: the JSON analysis, the Allan-deviation plot (SVG) per channel and a
//! page showing them.

use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{Html, IntoResponse};
use serde_json::json;

use super::extract::{RunIdParam, parse_run_id};
use super::plot::allan_svg;
use super::{AppError, AppState};
use crate::storage::NoiseChannelView;

async fn load(state: &AppState, run_id: i64) -> Result<(String, Vec<NoiseChannelView>), AppError> {
    let detail = state
        .store
        .run_detail(run_id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("no run with id {run_id}")))?;
    let channels = state.store.noise(run_id).await?;
    if channels.is_empty() {
        return Err(AppError::NotFound(format!(
            "run {run_id} has no noise analysis (procedure {:?})",
            detail.run.procedure
        )));
    }
    Ok((detail.run.serial.to_string(), channels))
}

/// `GET /api/runs/{id}/noise`
pub(super) async fn noise_json(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Json<Vec<NoiseChannelView>>, AppError> {
    Ok(Json(load(&state, run_id).await?.1))
}

/// `GET /runs/{id}/allan/{channel}.svg`
pub(super) async fn allan_plot(
    State(state): State<AppState>,
    path: Result<Path<(String, String)>, PathRejection>,
) -> Result<impl IntoResponse, AppError> {
    // A rejected path (not UTF-8 once percent-decoded) is the API's JSON 400, like the
    // other extractors' (`super::extract`), not axum's plain-text one.
    let Path((id, file)) =
        path.map_err(|e| AppError::BadRequest(format!("invalid plot path in the URL: {e}")))?;
    let run_id = parse_run_id(&id)?;
    let Some(channel) = file.strip_suffix(".svg") else {
        return Err(AppError::NotFound(format!(
            "no plot {file:?}: plots are named CHANNEL.svg"
        )));
    };
    let (serial, channels) = load(&state, run_id).await?;
    let view = channels
        .iter()
        .find(|c| c.channel == channel)
        .ok_or_else(|| AppError::NotFound(format!("run {run_id} has no channel {channel:?}")))?;
    Ok((
        [(header::CONTENT_TYPE, "image/svg+xml; charset=utf-8")],
        allan_svg(&serial, run_id, view),
    ))
}

/// `GET /runs/{id}/noise`: the plots and terms of every channel
/// (`web/templates/noise.html`).
pub(super) async fn noise_page(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Html<String>, AppError> {
    let (serial, channels) = load(&state, run_id).await?;
    let channels: Vec<_> = channels
        .iter()
        .map(|c| {
            let terms: Vec<_> = c
                .terms
                .iter()
                .map(|t| {
                    json!({
                        "term": t.term,
                        "value": format!("{:.4e}", t.value),
                        "u": format!("{:.2e}", t.u),
                        "unit": t.unit,
                    })
                })
                .collect();
            json!({ "name": c.channel, "terms": terms })
        })
        .collect();
    let html = state.templates.render(
        "noise.html",
        json!({ "run_id": run_id, "serial": serial, "channels": channels }),
    )?;
    Ok(Html(html))
}
