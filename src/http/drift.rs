//! How a device's coefficients moved between calibrations: one SVG per coefficient
//! (`GET /devices/{serial}/drift/{coefficient}.svg`, the value of each of the device's at
//! most [`DRIFT_POINTS`] most recent calibrations with its ±u bar, oldest left) and two runs
//! side by side (`GET /devices/{serial}/compare?a=RUN&b=RUN`, `web/templates/compare.html`):
//! every coefficient of both, the difference b − a and z = (b − a) / √(u_a² + u_b²).
//!
//! Coefficient ids are those of [`super::coefficient_list`]: `offset.ax`, `gain.ax`,
//! `accelerometer.b_x`, `gyro.M_xy`, …

use axum::extract::{Path, Query, State};
use axum::response::{Html, Response};
use serde::{Deserialize, Serialize};
use serde_json::json;
use strapcal_drivers::SerialNumber;

use super::api::unknown_device;
use super::coefficient_list::{Coefficient, coefficients, format_number, parse_id};
use super::errorbars::{Chart, Point, chart_svg};
use super::extract::parse_run_id;
use super::run_page::svg_response;
use super::{AppError, AppState};
use crate::storage::{MAX_DRIFT_POINTS, RunDetail};

/// Calibrations a drift plot shows at most: the most recent ones.
pub(super) const DRIFT_POINTS: usize = MAX_DRIFT_POINTS;

/// `|z|` above which a difference is flagged.
const Z_FLAG: f64 = 2.0;

/// The device named in the URL, as stored (404 if unknown).
async fn stored_device(state: &AppState, text: &str) -> Result<SerialNumber, AppError> {
    let serial = SerialNumber::parse(text)
        .map_err(|e| AppError::BadRequest(format!("invalid serial in the URL: {e}")))?;
    state
        .store
        .stored_serial(&serial)
        .await?
        .ok_or_else(|| unknown_device(&serial))
}

/// `GET /devices/{serial}/drift/{coefficient}.svg`
pub(super) async fn drift_plot(
    State(state): State<AppState>,
    Path((serial, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let serial = stored_device(&state, &serial).await?;
    let id = file.strip_suffix(".svg").unwrap_or(&file);
    let (which, shown) = parse_id(id).ok_or_else(|| {
        AppError::NotFound(format!(
            "no coefficient {id:?}: a drift plot is /devices/{serial}/drift/ID.svg with ID \
             offset.CHANNEL, gain.CHANNEL, accelerometer.PARAMETER or gyro.PARAMETER"
        ))
    })?;
    let points = state
        .store
        .coefficient_drift(&serial, &which, DRIFT_POINTS)
        .await?;
    if points.is_empty() {
        return Err(AppError::NotFound(format!(
            "device {serial} has no calibration with coefficient {id}"
        )));
    }
    let chart = Chart {
        title: format!(
            "{serial} · {id}: {} across {} calibration(s), ±u",
            shown.quantity,
            points.len()
        ),
        y_label: format!("{} [{}]", shown.quantity, shown.unit),
        x_label: "calibration run (oldest left)".into(),
        points: points
            .iter()
            .map(|p| {
                let (value, u) = (shown.value(p.value), shown.delta(p.u));
                Point {
                    label: format!("#{}", p.run_id),
                    title: format!(
                        "run {} ({} UTC): {} ± {} {}",
                        p.run_id,
                        p.calibrated_at.get(..19).unwrap_or(&p.calibrated_at),
                        format_number(value, 6),
                        format_number(u, 3),
                        shown.unit
                    ),
                    value,
                    u,
                }
            })
            .collect(),
        zero_band: false,
    };
    Ok(svg_response(chart_svg(&chart)))
}

/// `?a=RUN&b=RUN`, unvalidated.
#[derive(Deserialize)]
pub(super) struct CompareParams {
    a: Option<String>,
    b: Option<String>,
}

/// One coefficient of the comparison, formatted in its display unit.
#[derive(Serialize)]
struct CompareRow {
    id: String,
    unit: &'static str,
    quantity: &'static str,
    a: Option<String>,
    a_u: Option<String>,
    b: Option<String>,
    b_u: Option<String>,
    diff: Option<String>,
    /// z, formatted; `z_exact` in full precision (for machines: `data-z`).
    z: Option<String>,
    z_exact: Option<String>,
    flagged: bool,
}

/// `GET /devices/{serial}/compare?a=RUN&b=RUN`
pub(super) async fn compare(
    State(state): State<AppState>,
    Path(serial): Path<String>,
    query: Result<Query<CompareParams>, axum::extract::rejection::QueryRejection>,
) -> Result<Html<String>, AppError> {
    let Query(params) =
        query.map_err(|e| AppError::BadRequest(format!("invalid query string in the URL: {e}")))?;
    let a = run_param("a", params.a.as_deref())?;
    let b = run_param("b", params.b.as_deref())?;
    let serial = stored_device(&state, &serial).await?;
    let run_a = device_run(&state, &serial, "a", a).await?;
    let run_b = device_run(&state, &serial, "b", b).await?;
    let list_a = run_coefficients(&run_a);
    let list_b = run_coefficients(&run_b);
    let mut ids: Vec<&str> = list_a.iter().map(|c| c.id.as_str()).collect();
    for c in &list_b {
        if !ids.contains(&c.id.as_str()) {
            ids.push(&c.id);
        }
    }
    let find = |list: &[Coefficient], id: &str| list.iter().find(|c| c.id == id).cloned();
    let rows: Vec<CompareRow> = ids
        .iter()
        .filter_map(|id| {
            let (_, shown) = parse_id(id)?;
            let (ca, cb) = (find(&list_a, id), find(&list_b, id));
            let z = match (&ca, &cb) {
                (Some(ca), Some(cb)) => z_score(ca, cb),
                _ => None,
            };
            let diff = ca
                .as_ref()
                .zip(cb.as_ref())
                .map(|(ca, cb)| cb.value - ca.value);
            Some(CompareRow {
                id: id.to_string(),
                unit: shown.unit,
                quantity: shown.quantity,
                a: ca.as_ref().map(|c| format_number(shown.value(c.value), 6)),
                a_u: ca.as_ref().map(|c| format_number(shown.delta(c.u), 3)),
                b: cb.as_ref().map(|c| format_number(shown.value(c.value), 6)),
                b_u: cb.as_ref().map(|c| format_number(shown.delta(c.u), 3)),
                diff: diff.map(|d| format_number(shown.delta(d), 4)),
                z: z.map(|z| format!("{z:+.2}")),
                z_exact: z.map(|z| z.to_string()),
                flagged: z.is_some_and(|z| z.abs() > Z_FLAG),
            })
        })
        .collect();
    let html = state.templates.render(
        "compare.html",
        json!({
            "serial": serial,
            "a": run_a.run,
            "b": run_b.run,
            "rows": rows,
            "z_flag": Z_FLAG,
            "flagged": rows.iter().filter(|r| r.flagged).count(),
        }),
    )?;
    Ok(Html(html))
}

/// z = (b − a) / √(u_a² + u_b²): the difference in units of its standard uncertainty, the
/// two calibrations taken as independent (`None` when both u are 0).
fn z_score(a: &Coefficient, b: &Coefficient) -> Option<f64> {
    let u = a.u.hypot(b.u);
    (u > 0.0 && u.is_finite()).then(|| (b.value - a.value) / u)
}

/// `?{name}=` as a run id: missing or malformed is a 400 naming the parameter.
fn run_param(name: &str, text: Option<&str>) -> Result<i64, AppError> {
    let text = text.filter(|t| !t.is_empty()).ok_or_else(|| {
        AppError::BadRequest(format!(
            "?{name}= is missing: compare two runs with ?a=RUN&b=RUN"
        ))
    })?;
    parse_run_id(text).map_err(|_| {
        AppError::BadRequest(format!(
            "invalid ?{name}={text:?}: a run id is a positive integer written without sign or leading zeros"
        ))
    })
}

/// Run `run_id` (`?{name}=`) of `serial` with its coefficients: 404 if unknown or without
/// coefficients, 400 if it is another device's.
async fn device_run(
    state: &AppState,
    serial: &SerialNumber,
    name: &str,
    run_id: i64,
) -> Result<RunDetail, AppError> {
    let detail = state
        .store
        .run_detail(run_id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("no run with id {run_id} (?{name}=)")))?;
    if detail.run.serial != *serial {
        return Err(AppError::BadRequest(format!(
            "run {run_id} (?{name}=) is a run of device {}, not of {serial}",
            detail.run.serial
        )));
    }
    if run_coefficients(&detail).is_empty() {
        return Err(AppError::NotFound(format!(
            "run {run_id} (?{name}=) of {serial} produced no coefficients (status {}, procedure {})",
            detail.run.status.as_str(),
            detail.run.procedure
        )));
    }
    Ok(detail)
}

fn run_coefficients(detail: &RunDetail) -> Vec<Coefficient> {
    let channels = detail
        .coefficients
        .as_ref()
        .map(|c| c.channels.as_slice())
        .unwrap_or_default();
    coefficients(
        channels,
        detail.accelerometer.as_ref(),
        detail.gyro.as_ref(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_is_the_difference_over_the_combined_uncertainty() {
        let c = |value, u| Coefficient {
            id: "gain.ax".into(),
            value,
            u,
        };
        let z = z_score(&c(1.0, 3e-6), &c(1.000005, 4e-6)).unwrap();
        assert!((z - 1.0).abs() < 1e-9, "{z}");
        assert!(z_score(&c(1.0, 0.0), &c(2.0, 0.0)).is_none());
        assert!(run_param("a", None).is_err());
        assert!(run_param("b", Some("01")).is_err());
        assert_eq!(run_param("a", Some("12")).unwrap(), 12);
    }
}
