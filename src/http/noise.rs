//! Noise runs over HTTP: the JSON analysis, the Allan-deviation plot (SVG) per channel and a
//! page showing them.

use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{Html, IntoResponse};
use html_escape::{encode_double_quoted_attribute as attr, encode_text as text};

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

/// `GET /runs/{id}/noise`: the plots and terms of every channel.
pub(super) async fn noise_page(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Html<String>, AppError> {
    let (serial, channels) = load(&state, run_id).await?;
    let mut body = format!(
        "<h1>Noise run #{run_id} of <a href=\"/devices/{s}\">{t}</a></h1>\n\
         <p><a href=\"/api/runs/{run_id}/noise\">JSON</a></p>\n",
        s = attr(&serial),
        t = text(&serial)
    );
    for c in &channels {
        body.push_str(&format!(
            "<section><h2>{name}</h2>\n<img src=\"/runs/{run_id}/allan/{file}.svg\" alt=\"Allan deviation of {name}\">\n\
             <table><thead><tr><th>term</th><th>value</th><th>u</th><th>unit</th></tr></thead><tbody>\n",
            name = text(&c.channel),
            file = attr(&c.channel),
        ));
        for t in &c.terms {
            body.push_str(&format!(
                "<tr><td>{}</td><td class=\"num\">{:.4e}</td><td class=\"num\">{:.2e}</td><td>{}</td></tr>\n",
                text(&t.term),
                t.value,
                t.u,
                text(&t.unit)
            ));
        }
        body.push_str("</tbody></table></section>\n");
    }
    Ok(Html(format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>strapcal — noise run {run_id}</title>\
         <link rel=\"stylesheet\" href=\"/static/style.css\"></head><body>\n{body}</body></html>\n"
    )))
}
