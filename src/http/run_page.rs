//! One run's page (`GET /runs/{id}`, `web/templates/run.html`): its header (device, procedure,
//! status, station, operator, times), measurements with limits and verdicts, events, stored
//! configuration, reference, the coefficients it produced, its verification residuals
//! plotted against their u (`GET /runs/{id}/residuals/{accelerometer|gyro}.svg`) and its
//! downloads: the run JSON (`/api/runs/{id}`), and for a run with recorded sensor segments
//! `GET /runs/{id}/samples.csv` (the sensor CSV of `strapcal export RUN --samples`,
//! docs/sensor-csv.md) and `GET /runs/{id}/segments.csv` (one row per segment). Handlers are
//! thin: the data come from the store, the layout from the template.

use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{Html, IntoResponse, Response};
use serde::Serialize;
use serde_json::json;
use tokio_util::io::ReaderStream;

use super::coefficient_list::format_number;
use super::errorbars::{Chart, Point, chart_svg};
use super::extract::{RunIdParam, parse_run_id};
use super::page::channel_table;
use super::sensors::{accelerometer_tables, deg_per_h, gyro_tables, mg, residual_rows};
use super::{AppError, AppState};
use crate::sensor_csv::export::{RunSegments, run_samples, write_segment_summary};
use crate::sensor_csv::{segment_rows, write_segments};
use crate::storage::{MeasurementRecord, ResidualView, RunDetail};

/// Bytes of CSV text buffered between the writer and the connection.
const CSV_CHUNK_BYTES: usize = 64 * 1024;

/// Significant digits of the measurement table.
const DIGITS: usize = 6;

/// One measurement, formatted.
#[derive(Serialize)]
struct MeasurementRow {
    step: String,
    channel: Option<String>,
    name: String,
    value: String,
    u: String,
    unit: String,
    lower_limit: Option<String>,
    upper_limit: Option<String>,
    verdict: Option<String>,
}

impl From<&MeasurementRecord> for MeasurementRow {
    fn from(m: &MeasurementRecord) -> Self {
        Self {
            step: m.step.clone(),
            channel: m.channel.clone(),
            name: m.name.clone(),
            value: format_number(m.value, DIGITS),
            u: format_number(m.u, 3),
            unit: m.unit.clone(),
            lower_limit: m.lower_limit.map(|v| format_number(v, DIGITS)),
            upper_limit: m.upper_limit.map(|v| format_number(v, DIGITS)),
            verdict: m.verdict.clone(),
        }
    }
}

/// `GET /runs/{id}`
pub(super) async fn run_page(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Html<String>, AppError> {
    let detail = state
        .store
        .run_detail(run_id)
        .await?
        .ok_or_else(|| unknown_run(run_id))?;
    let (segments, samples) = state.store.sensor_segment_totals(run_id).await?;
    let accelerometer = detail.accelerometer.as_ref();
    let gyro = detail.gyro.as_ref();
    let verify = |r: &[ResidualView]| r.iter().any(|r| r.use_ == "verify");
    let plots: Vec<&str> = [
        accelerometer
            .filter(|a| verify(&a.estimate.residuals))
            .map(|_| "accelerometer"),
        gyro.filter(|g| verify(&g.estimate.residuals))
            .map(|_| "gyro"),
    ]
    .into_iter()
    .flatten()
    .collect();
    let RunDetail {
        run,
        config_toml,
        measurements,
        events,
        coefficients,
        ..
    } = &detail;
    let failed = measurements
        .iter()
        .filter(|m| m.verdict.as_deref() == Some("fail"))
        .count();
    let html = state.templates.render(
        "run.html",
        json!({
            "run": run,
            "config_toml": config_toml,
            "measurements": measurements.iter().map(MeasurementRow::from).collect::<Vec<_>>(),
            "failed": failed,
            "events": events,
            "reference": {
                "instrument": run.reference_instrument,
                "certificate": run.reference_certificate,
                "value_v": format_number(run.reference_value_v, DIGITS),
                "u_v": format_number(run.reference_u_v, 3),
            },
            "channels": coefficients.as_ref().and_then(channel_table),
            "accelerometer": accelerometer.map(accelerometer_tables),
            "gyro": gyro.map(gyro_tables),
            "residuals": residual_rows(accelerometer, gyro),
            "residual_plots": plots,
            "segments": segments,
            "samples": samples,
        }),
    )?;
    Ok(Html(html))
}

/// `GET /runs/{id}/samples.csv`: every recorded sample, as `strapcal export RUN --samples`
/// writes it, streamed segment by segment (a run's CSV can be far larger than its stored
/// segments: ~17 numbers of text per sample).
pub(super) async fn samples_csv(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Response, AppError> {
    let run = recorded(&state, run_id).await?;
    let mut preamble = Vec::new();
    write_segments(&mut preamble, &run.metadata, &[])
        .map_err(|e| AppError::Template(format!("writing samples.csv of run {run_id}: {e}")))?;
    let (mut writer, reader) = tokio::io::duplex(CSV_CHUNK_BYTES);
    tokio::spawn(async move {
        use tokio::io::AsyncWriteExt as _;
        if writer.write_all(&preamble).await.is_err() {
            return;
        }
        for segment in &run.segments {
            let rows = match segment_rows(&run.metadata, segment) {
                Ok(rows) => rows,
                Err(e) => {
                    tracing::error!(%e, run_id, "writing samples.csv failed");
                    return;
                }
            };
            // The client went away: stop.
            if writer.write_all(&rows).await.is_err() {
                return;
            }
        }
        let _ = writer.shutdown().await;
    });
    let body = Body::from_stream(ReaderStream::with_capacity(reader, CSV_CHUNK_BYTES));
    Ok(csv_response(run_id, "samples", body))
}

/// `GET /runs/{id}/segments.csv`: one row per recorded segment with its sample means.
pub(super) async fn segments_csv(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Response, AppError> {
    let run = recorded(&state, run_id).await?;
    let mut body = Vec::new();
    write_segment_summary(&mut body, &run.segments)
        .map_err(|e| AppError::Template(format!("writing segments.csv of run {run_id}: {e}")))?;
    Ok(csv_response(run_id, "segments", body))
}

/// The recorded segments of `run_id`, or the 404 saying why there are none.
async fn recorded(state: &AppState, run_id: i64) -> Result<RunSegments, AppError> {
    if let Some(run) = run_samples(&state.store, run_id).await? {
        return Ok(run);
    }
    match state.store.run_detail(run_id).await? {
        None => Err(unknown_run(run_id)),
        Some(detail) => Err(AppError::NotFound(format!(
            "run {run_id} ({} of {}) has no recorded sensor segments{}",
            detail.run.procedure,
            detail.run.serial,
            if detail.run.procedure == "noise" {
                format!(
                    "; a noise recording is exported with `strapcal export {run_id} --samples FILE`"
                )
            } else {
                String::new()
            }
        ))),
    }
}

fn csv_response(run_id: i64, what: &str, body: impl Into<Body>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8".to_owned()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"run-{run_id}-{what}.csv\""),
            ),
        ],
        body.into(),
    )
        .into_response()
}

/// `GET /runs/{id}/residuals/{accelerometer|gyro}.svg`: the set's verification residuals
/// (mg or °/h), each axis of each verification segment with its ±u bar and ±2u band.
pub(super) async fn residual_plot(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let run_id = parse_run_id(&id)?;
    let kind = file
        .strip_suffix(".svg")
        .filter(|k| matches!(*k, "accelerometer" | "gyro"))
        .ok_or_else(|| {
            AppError::NotFound(format!(
                "no residual plot {file:?}: accelerometer.svg or gyro.svg"
            ))
        })?;
    let (accelerometer, gyro) = state.store.run_sensor_sets(run_id).await?;
    let residuals = match kind {
        "accelerometer" => {
            accelerometer.map(|s| (s.estimate.residuals, "mg", mg as fn(f64) -> f64))
        }
        _ => gyro.map(|s| (s.estimate.residuals, "°/h", deg_per_h as fn(f64) -> f64)),
    };
    let Some((residuals, unit, convert)) = residuals else {
        return Err(AppError::NotFound(format!(
            "run {run_id} has no {kind} set"
        )));
    };
    let points = residuals
        .iter()
        .filter(|r| r.use_ == "verify")
        .flat_map(|r| {
            (0..3).map(move |k| {
                let axis = ["x", "y", "z"][k];
                let (value, u) = (convert(r.value[k]), convert(r.u[k]));
                Point {
                    label: format!("{} {axis}", r.segment),
                    title: format!(
                        "segment {} {axis}: {value:+.4} ± {u:.4} {unit} ({:+.2} u)",
                        r.segment,
                        value / u
                    ),
                    value,
                    u,
                }
            })
        })
        .collect();
    let svg = chart_svg(&Chart {
        title: format!("run {run_id}: {kind} verification residuals, ±u bars, ±2u band"),
        y_label: format!("measured − predicted [{unit}]"),
        x_label: "segment and axis".into(),
        points,
        zero_band: true,
    });
    Ok(svg_response(svg))
}

/// An SVG document answer.
pub(super) fn svg_response(svg: String) -> Response {
    (
        [(header::CONTENT_TYPE, "image/svg+xml; charset=utf-8")],
        svg,
    )
        .into_response()
}

fn unknown_run(run_id: i64) -> AppError {
    AppError::NotFound(format!("no run with id {run_id}"))
}
