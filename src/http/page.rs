//! One device's page (`web/templates/device.html`): its NVM state, current channel
//! coefficients, the accelerometer and gyro tables of [`super::sensors`] (a set fitted
//! against a channel set that is no longer current is marked stale), one drift plot per
//! coefficient of the current sets ([`super::drift`]), one plot per parameter of the current
//! thermal set against temperature ([`super::thermal`]), a form comparing two of its
//! calibrations, and its whole run history. The overview and the device list are in
//! [`super::overview`].

use axum::extract::State;
use axum::http::header;
use axum::response::{Html, IntoResponse, Redirect, Response};
use serde::Serialize;
use serde_json::json;

use super::coefficient_list::{coefficients as coefficient_list, parse_id};
use super::drift::DRIFT_POINTS;
use super::extract::SerialParam;
use super::sensors::{accelerometer_tables, gyro_tables, residual_rows};
use super::thermal::thermal_section;
use super::{AppError, AppState, api::unknown_device};
use crate::storage::CoefficientsView;

/// The style sheet, embedded at build time.
const STYLE_CSS: &str = include_str!("../../web/style.css");

/// `GET /static/style.css`
pub(super) async fn style_css() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/css; charset=utf-8"),
            // Embedded at build time: it changes only with the station's version.
            (header::CACHE_CONTROL, "public, max-age=3600"),
        ],
        STYLE_CSS,
    )
}

/// `GET /devices/{serial}`: one index lookup; a serial asked in another case is redirected
/// to the device's own spelling.
pub(super) async fn device(
    State(state): State<AppState>,
    SerialParam(serial): SerialParam,
) -> Result<Response, AppError> {
    let device = state
        .store
        .device(&serial)
        .await?
        .ok_or_else(|| unknown_device(&serial))?;
    if device.serial != serial {
        return Ok(Redirect::permanent(&format!("/devices/{}", device.serial)).into_response());
    }
    let coefficients = state.store.current_coefficients(&device.serial).await?;
    let history = state.store.history(&device.serial).await?;
    let accelerometer = coefficients.as_ref().and_then(|v| v.accelerometer.as_ref());
    let gyro = coefficients.as_ref().and_then(|v| v.gyro.as_ref());
    let html = state.templates.render(
        "device.html",
        json!({
            "d": device,
            "nvm": device.nvm,
            "model": coefficients.as_ref().and_then(|v| v.model.as_ref()),
            "model_crc": coefficients.as_ref().and_then(|v| v.model.as_ref()).map(|w| format!("0x{:08X}", w.image_crc)),
            "acceptance": coefficients.as_ref().and_then(|v| v.acceptance.as_ref()),
            "channels": coefficients.as_ref().and_then(channel_table),
            "accelerometer": accelerometer.map(accelerometer_tables),
            "gyro": gyro.map(gyro_tables),
            "residuals": residual_rows(accelerometer, gyro),
            "drift": drift_groups(coefficients.as_ref()),
            "drift_limit": DRIFT_POINTS,
            "thermal": coefficients.as_ref().and_then(|v| v.thermal.as_ref()).map(thermal_section),
            "compare_runs": history.iter().filter(|r| r.coefficient_set_id.is_some() || !r.sensor_sets.is_empty()).collect::<Vec<_>>(),
            "history": history,
        }),
    )?;
    Ok(Html(html).into_response())
}

/// The current channel set, offsets in µV and gains as ppm deviation from 1.
#[derive(Serialize)]
pub(super) struct ChannelTable {
    run_id: i64,
    calibrated_at: String,
    rows: Vec<ChannelRow>,
}

#[derive(Serialize)]
struct ChannelRow {
    index: u32,
    name: String,
    offset_uv: String,
    offset_u_uv: String,
    gain: String,
    gain_ppm: String,
    gain_u_ppm: String,
}

pub(super) fn channel_table(view: &CoefficientsView) -> Option<ChannelTable> {
    if view.channels.is_empty() {
        return None;
    }
    let rows = view
        .channels
        .iter()
        .map(|c| ChannelRow {
            index: c.index,
            name: c.name.clone(),
            offset_uv: format_offset_uv(c.offset_v),
            offset_u_uv: format_offset_uv(c.offset_u_v)
                .trim_start_matches('+')
                .to_owned(),
            gain: format_gain(c.gain),
            gain_ppm: format_ppm(c.gain - 1.0),
            gain_u_ppm: format_ppm(c.gain_u).trim_start_matches('+').to_owned(),
        })
        .collect();
    Some(ChannelTable {
        run_id: view.run_id,
        calibrated_at: view.calibrated_at.clone(),
        rows,
    })
}

/// An offset in volts, shown in µV: `+123.456`.
pub(crate) fn format_offset_uv(offset_v: f64) -> String {
    format!("{:+.3}", offset_v * 1e6)
}

/// A dimensionless gain: `1.0000123`.
pub(crate) fn format_gain(gain: f64) -> String {
    format!("{gain:.7}")
}

/// A dimensionless ratio shown in ppm: `+12.30`.
pub(crate) fn format_ppm(ratio: f64) -> String {
    format!("{:+.2}", ratio * 1e6)
}

/// One group of drift plots on the device page.
#[derive(Serialize)]
struct DriftGroup {
    title: &'static str,
    coefficients: Vec<DriftEntry>,
}

#[derive(Serialize)]
struct DriftEntry {
    id: String,
    label: String,
    unit: &'static str,
}

/// The drift plots of every coefficient of the current sets, by group.
fn drift_groups(view: Option<&CoefficientsView>) -> Vec<DriftGroup> {
    let Some(view) = view else {
        return Vec::new();
    };
    let list = coefficient_list(
        &view.channels,
        view.accelerometer.as_ref(),
        view.gyro.as_ref(),
    );
    let groups = [
        ("offset", "Channel offsets"),
        ("gain", "Channel gains"),
        ("accelerometer", "Accelerometers"),
        ("gyro", "Gyros"),
    ];
    groups
        .into_iter()
        .filter_map(|(group, title)| {
            let coefficients: Vec<DriftEntry> = list
                .iter()
                .filter_map(|c| {
                    let (g, name) = c.id.split_once('.')?;
                    if g != group {
                        return None;
                    }
                    // Only ids a URL can carry (a channel name of other characters has none).
                    let (_, shown) = parse_id(&c.id)?;
                    Some(DriftEntry {
                        id: c.id.clone(),
                        label: format!("{} {name}", shown.quantity),
                        unit: shown.unit,
                    })
                })
                .collect();
            (!coefficients.is_empty()).then_some(DriftGroup {
                title,
                coefficients,
            })
        })
        .collect()
}
