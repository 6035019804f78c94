//! One device's page, with its whole run history and the accelerometer and gyro tables of
//! [`super::sensors`] (the overview and the device list are in [`super::overview`]).
//!
//! Everything that comes from the database is HTML-escaped. No JavaScript.

use axum::extract::State;
use axum::http::header;
use axum::response::{Html, IntoResponse, Redirect, Response};
use html_escape::{encode_double_quoted_attribute as attr, encode_text as text};

use super::extract::SerialParam;
use super::sensors::{sensor_summary, sensor_tables};
use super::{AppError, AppState, api::unknown_device};
use crate::storage::{CoefficientsView, DeviceSummary, NvmView, RunSummary, StorageError, Store};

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
    let section = DeviceSection::load(&state.store, device).await?;
    let title = format!("strapcal station — {serial}");
    Ok(Html(layout(&title, &section.render(None))).into_response())
}

/// One device with what its section shows.
struct DeviceSection {
    device: DeviceSummary,
    coefficients: Option<CoefficientsView>,
    history: Vec<RunSummary>,
}

impl DeviceSection {
    async fn load(store: &Store, device: DeviceSummary) -> Result<Self, StorageError> {
        let coefficients = store.current_coefficients(&device.serial).await?;
        let history = store.history(&device.serial).await?;
        Ok(Self {
            device,
            coefficients,
            history,
        })
    }

    /// The section, showing at most `max_runs` runs (all, and the sensor tables, if `None`).
    fn render(&self, max_runs: Option<usize>) -> String {
        let d = &self.device;
        let serial = d.serial.as_str();
        let mut out = format!(
            "<section class=\"device\">\n<h2><a href=\"/devices/{href}\">{serial}</a></h2>\n\
             <p class=\"meta\">firmware {firmware} · first seen {first_seen} · {runs} run(s)</p>\n",
            href = attr(serial),
            serial = text(serial),
            firmware = text(&d.firmware_version),
            first_seen = time(&d.first_seen),
            runs = d.runs,
        );
        out.push_str(&nvm_status(d.nvm.as_ref()));
        match &self.coefficients {
            Some(view) if !view.channels.is_empty() => out.push_str(&coefficients_table(view)),
            _ => out.push_str("<p class=\"empty\">No current channel coefficients.</p>\n"),
        }
        let accelerometer = self
            .coefficients
            .as_ref()
            .and_then(|v| v.accelerometer.as_ref());
        let gyro = self.coefficients.as_ref().and_then(|v| v.gyro.as_ref());
        if max_runs.is_none() {
            out.push_str(&sensor_tables(accelerometer, gyro));
        } else {
            out.push_str(&sensor_summary(accelerometer, gyro));
        }
        let shown = max_runs.unwrap_or(usize::MAX).min(self.history.len());
        out.push_str(&history_table(&self.history[..shown]));
        if shown < self.history.len() {
            out.push_str(&format!(
                "<p class=\"more\"><a href=\"/devices/{}\">all {} runs</a></p>\n",
                attr(serial),
                self.history.len()
            ));
        }
        out.push_str("</section>\n");
        out
    }
}

/// What the station knows of the block's NVM; a warning when it does not hold the current
/// channel set.
fn nvm_status(nvm: Option<&NvmView>) -> String {
    match nvm {
        None => String::new(),
        Some(v) if v.holds_current_set => format!(
            "<p class=\"nvm\">NVM: {state} (run <a href=\"/api/runs/{run}\">#{run}</a>) — {message}</p>\n",
            state = v.state,
            run = v.run_id,
            message = text(&v.message),
        ),
        Some(v) => format!(
            "<p class=\"nvm nvm-warning\" role=\"alert\">The block's NVM does not hold the current \
             channel set. NVM: {state} (run <a href=\"/api/runs/{run}\">#{run}</a>) — {message}</p>\n",
            state = v.state,
            run = v.run_id,
            message = text(&v.message),
        ),
    }
}

/// The page around `body`.
fn layout(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{title}</title>\n<link rel=\"stylesheet\" href=\"/static/style.css\">\n\
         </head>\n<body>\n<header><h1><a href=\"/\">strapcal</a> calibration station</h1></header>\n\
         <main>\n{body}</main>\n</body>\n</html>\n",
        title = text(title),
    )
}

/// The current coefficients of one device, offsets in µV and gains as ppm deviation from 1.
fn coefficients_table(view: &CoefficientsView) -> String {
    let mut out = format!(
        "<table class=\"coefficients\">\n<caption>Current channel coefficients — run \
         <a href=\"/api/runs/{run}\">#{run}</a>, calibrated {at}. \
         Corrected reading = (V<sub>nominal</sub> − offset) / gain; u = uncertainty.</caption>\n\
         <thead><tr><th>#</th><th>channel</th><th>offset (µV)</th><th>± u (µV)</th>\
         <th>gain</th><th>gain − 1 (ppm)</th><th>± u (ppm)</th></tr></thead>\n<tbody>\n",
        run = view.run_id,
        at = time(&view.calibrated_at),
    );
    for c in &view.channels {
        out.push_str(&format!(
            "<tr><td>{index}</td><td>{name}</td><td class=\"num\">{offset_uv}</td>\
             <td class=\"num u\">{offset_u_uv}</td><td class=\"num\">{gain}</td>\
             <td class=\"num\">{gain_ppm}</td><td class=\"num u\">{gain_u_ppm}</td></tr>\n",
            index = c.index,
            name = text(&c.name),
            offset_uv = format_offset_uv(c.offset_v),
            offset_u_uv = format_offset_uv(c.offset_u_v).trim_start_matches('+'),
            gain = format_gain(c.gain),
            gain_ppm = format_ppm(c.gain - 1.0),
            gain_u_ppm = format_ppm(c.gain_u).trim_start_matches('+'),
        ));
    }
    out.push_str("</tbody>\n</table>\n");
    out
}

/// A run history table.
fn history_table(runs: &[RunSummary]) -> String {
    if runs.is_empty() {
        return "<p class=\"empty\">No runs.</p>\n".to_owned();
    }
    let mut out = String::from(
        "<table class=\"runs\">\n<thead><tr><th>run</th><th>started</th><th>ended</th>\
         <th>status</th><th>procedure</th><th>NVM</th><th>operator</th><th>station</th>\
         <th>reference</th><th>failed / measurements</th></tr></thead>\n<tbody>\n",
    );
    for run in runs {
        let current = if run.is_current {
            " <span class=\"badge\">current</span>"
        } else {
            ""
        };
        out.push_str(&format!(
            "<tr><td><a href=\"/api/runs/{id}\">#{id}</a></td><td>{started}</td><td>{ended}</td>\
             <td><span class=\"status status-{status}\">{status}</span>{current}</td>\
             <td>{procedure}</td><td>{nvm}</td><td>{operator}</td><td>{station}</td>\
             <td title=\"{instrument}\">{certificate}</td><td class=\"num\">{failed} / {total}</td>\
             </tr>\n{reason}",
            id = run.id,
            started = time(&run.started_at),
            ended = run.ended_at.as_deref().map(time).unwrap_or_default(),
            status = run.status.as_str(),
            procedure = if run.procedure == "noise" && run.status.as_str() == "passed" {
                format!("<a href=\"/runs/{}/noise\">noise</a>", run.id)
            } else {
                text(&run.procedure).into_owned()
            },
            nvm = run.nvm_state.map_or("", |s| s.as_str()),
            operator = text(&run.operator),
            station = text(&run.station_id),
            instrument = attr(&run.reference_instrument),
            certificate = text(&run.reference_certificate),
            failed = run.failed_measurements,
            total = run.measurements,
            // The reason of a failed or aborted run gets a full-width row of its own.
            reason = match run.reason.as_deref() {
                Some(reason) => format!(
                    "<tr class=\"reason-row\"><td></td><td colspan=\"9\" class=\"reason\">{}</td></tr>\n",
                    text(reason)
                ),
                None => String::new(),
            },
        ));
    }
    out.push_str("</tbody>\n</table>\n");
    out
}

/// An RFC 3339 timestamp shown to the second, in a `<time>` element.
pub(super) fn time(rfc3339: &str) -> String {
    let shown = match rfc3339.get(..19) {
        Some(seconds) => format!("{} UTC", seconds.replacen('T', " ", 1)),
        None => rfc3339.to_owned(),
    };
    format!(
        "<time datetime=\"{}\">{}</time>",
        attr(rfc3339),
        text(&shown)
    )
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
