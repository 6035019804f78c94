//! Noise runs over HTTP: the JSON analysis, the Allan-deviation plot (SVG) per channel and a
//! page showing them; the terms in volts and in sensor units (`crate::noise_units`).

use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{Html, IntoResponse};
use serde_json::json;

use super::extract::{RunIdParam, parse_run_id};
use super::plot::allan_svg;
use super::{AppError, AppState};
use crate::noise_units::{NoiseChannelUnits, with_sensor_units};
use crate::storage::{NoiseChannelView, NoiseTermView};
use strapcal_drivers::SerialNumber;
use strapcal_procedures::allan::{FitCheck, TauRange};

async fn load(
    state: &AppState,
    run_id: i64,
) -> Result<(SerialNumber, Vec<NoiseChannelView>), AppError> {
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
    Ok((detail.run.serial, channels))
}

/// The channels of noise run `run_id` with their terms in sensor units, and its serial.
async fn load_with_units(
    state: &AppState,
    run_id: i64,
) -> Result<(SerialNumber, Vec<NoiseChannelUnits>), AppError> {
    let (serial, channels) = load(state, run_id).await?;
    let channels = with_sensor_units(&state.store, &serial, channels).await?;
    Ok((serial, channels))
}

/// `GET /api/runs/{id}/noise`: every channel as stored (terms in volts units) with
/// `sensor_terms`, `sensor_scale` and `sensor_units_reason` (`crate::noise_units`).
pub(super) async fn noise_json(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Json<Vec<NoiseChannelUnits>>, AppError> {
    Ok(Json(load_with_units(&state, run_id).await?.1))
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
        allan_svg(serial.as_str(), run_id, view),
    ))
}

/// A term's value ± u as the page shows it.
fn shown(t: &NoiseTermView) -> serde_json::Value {
    json!({
        "term": t.term,
        "value": format!("{:.4e}", t.value),
        "u": format!("{:.2e}", t.u),
        "unit": t.unit,
    })
}

/// `GET /runs/{id}/noise`: the plots and terms of every channel, in volts and in sensor
/// units (`web/templates/noise.html`).
pub(super) async fn noise_page(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Html<String>, AppError> {
    let (serial, channels) = load_with_units(&state, run_id).await?;
    let channels: Vec<_> = channels
        .iter()
        .map(|c| {
            let sensor = c.sensor_terms.as_deref().unwrap_or_default();
            let terms: Vec<_> = c
                .channel
                .terms
                .iter()
                .map(|t| {
                    let mut row = shown(t);
                    if let Some(s) = sensor.iter().find(|s| s.term == t.term) {
                        row["sensor"] = shown(s);
                    }
                    row
                })
                .collect();
            let scale = c.sensor_scale.as_ref().map(|s| {
                json!({
                    "kind": s.kind.as_str(),
                    "axis": s.axis,
                    "v_per_unit": format!("{:.6e}", s.v_per_si_unit),
                    "u_rel": format!("{:.1e}", s.v_per_si_unit_u / s.v_per_si_unit),
                    "si_unit": s.si_unit,
                    "sensor_set_id": s.sensor_set_id,
                    "sensor_run_id": s.sensor_run_id,
                    "channel_set_id": s.channel_set_id,
                    "channel_run_id": s.channel_run_id,
                    "stale": s.stale,
                })
            });
            json!({
                "name": c.channel.channel,
                "input": c.channel.input,
                "terms": terms,
                "scale": scale,
                "reason": c.sensor_units_reason,
                "fit": c.channel.fit_check.as_ref().map(fit_view),
            })
        })
        .collect();
    let html = state.templates.render(
        "noise.html",
        json!({ "run_id": run_id, "serial": serial.as_str(), "channels": channels }),
    )?;
    Ok(Html(html))
}

/// The goodness-of-fit check as the page shows it (procedures' `allan::FitCheck`).
fn fit_view(f: &FitCheck) -> serde_json::Value {
    let ranges = |r: &[TauRange]| {
        r.iter()
            .map(|r| format!("{:.3}–{:.3} s", r.from_s, r.to_s))
            .collect::<Vec<_>>()
            .join(", ")
    };
    json!({
        "fits": f.fits,
        "chi2": f.chi2.map(|c| format!("{c:.2}")),
        "dof": f.dof,
        "p_value": f.p_value.map(|p| format!("{p:.3}")),
        "level": f.level,
        "range": ranges(std::slice::from_ref(&f.range)),
        "failing": ranges(&f.failing),
        "whole_curve_failing": f.whole_curve.as_ref().map(|w| ranges(&w.failing)),
        "whole_curve_p": f.whole_curve.as_ref().and_then(|w| w.p_value).map(|p| format!("{p:.3}")),
    })
}
