//! The station's HTTP server: a small server-rendered page and a read-only JSON API over the
//! [`Store`](crate::storage::Store), with work per request bounded by its page size.
//!
//! Routes:
//! - `GET /` — station status, a serial search and the most recent runs (HTML);
//! - `GET /devices?q=&after=&limit=` — a page of devices, optionally those whose serial
//!   starts with `q` ignoring case (HTML);
//! - `GET /devices/{serial}` — one device with its whole run history and its current
//!   accelerometer and gyro sets (HTML; another case of the serial redirects);
//! - `GET /static/style.css` — the page's style sheet;
//! - `GET /api/devices?q=&after=&limit=` — [`DevicePage`](crate::storage::DevicePage):
//!   `{"devices": [...], "next": cursor or null}` (keyset pagination, limit 1–200, 50 by
//!   default; `next` also as a `Link: rel="next"` header);
//! - `GET /api/devices/{serial}/coefficients` — `CoefficientsView` (channel, accelerometer
//!   and gyro sets);
//! - `GET /api/devices/{serial}/runs` — `Vec<RunSummary>`, newest first;
//! - `GET /api/runs/{id}` — `RunDetail`;
//! - `GET /api/runs/{id}/noise` — `Vec<NoiseChannelUnits>` of a noise run (each
//!   `NoiseChannelView` with its terms in sensor units, `crate::noise_units`);
//! - `GET /runs/{id}/noise` — a noise run's plots and terms, volts and sensor units (HTML);
//! - `GET /runs/{id}/allan/{channel}.svg` — one channel's Allan-deviation plot (SVG).
//! - `GET /runs/{id}` — one run: header, measurements with limits and verdicts, events,
//!   configuration, reference, coefficients, residual plots, downloads (HTML);
//! - `GET /runs/{id}/residuals/{accelerometer|gyro}.svg` — verification residuals ± u (SVG);
//! - `GET /runs/{id}/samples.csv` — the run's recorded samples (the sensor CSV of
//!   `strapcal export RUN --samples`; 404 without recorded segments);
//! - `GET /runs/{id}/segments.csv` — one row per recorded segment with its sample means;
//! - `GET /devices/{serial}/drift/{coefficient}.svg` — one coefficient (`offset.ax`,
//!   `gain.ax`, `accelerometer.b_x`, `gyro.M_xy`, …) across the device's at most 100 most
//!   recent calibrations, ± u bars (SVG);
//! - `GET /api/devices/{serial}/thermal?temperature_c=T` — the current thermal set's
//!   parameters at one temperature (`CompensationView`);
//! - `GET /devices/{serial}/thermal/{accelerometer|gyro|channels}/{index}.svg` — parameter
//!   `index` (0-based, the model's order) of the current thermal set against temperature:
//!   points ± u, the fit with its ±u band, heating and cooling curves (SVG);
//! - `GET /devices/{serial}/compare?a=RUN&b=RUN` — two of the device's runs side by side:
//!   each coefficient, the difference and z = diff / √(u_a² + u_b²) (HTML).
//! - `GET /runs/{id}/certificate`, `GET /runs/{id}/certificate.pdf`,
//!   `GET /api/runs/{id}/certificate` — a passed run's calibration certificate (HTML for
//!   print, PDF, JSON), `POST /runs/{id}/certificate/signoff` — an engineer authorizes it
//!   (`certificate.rs`); `GET /static/certificate.css` — its print style sheet.
//!
//! - `GET /panel`, `GET /static/panel.js`, `GET /api/panel`, `GET /api/panel/events`
//!   (server-sent events), `POST /api/panel/runs`, `POST /api/panel/runs/{id}/abort`,
//!   `POST /api/panel/runs/{id}/answer`, `GET /panel/runs/{id}/prompt/{seq}.svg` — the
//!   operator panel (`panel.rs`; start, follow, answer and abort runs; docs/panel.md).
//!
//! Errors are JSON `{"error": "..."}` with status 400 (bad serial, run id or query in the
//! URL), 403 (a `Host` or `Origin` not allowed), 404 (unknown device, run or route), 405
//! (a method the route does not serve), 503 + `Retry-After` (overloaded: too many requests
//! in flight, a request past its time, the database busy) or 500 (details only in the
//! log). How the server bounds its work and what it sends: `docs/http.md`.

mod api;
pub mod auth;
mod certificate;
mod coefficient_list;
mod drift;
mod error;
mod errorbars;
mod extract;
mod guard;
mod noise;
mod overview;
mod page;
mod panel;
mod plot;
mod run_page;
mod sensors;
mod server;
mod templates;
mod thermal;
mod thermal_plot;

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::error_handling::HandleErrorLayer;
use axum::extract::DefaultBodyLimit;
use axum::middleware::from_fn_with_state;
use axum::routing::{get, post};
use tower::ServiceBuilder;
use tower_http::compression::CompressionLayer;

use crate::config::HttpConfig;
use crate::panel::{Panel, PanelSettings};
use crate::storage::Store;

pub use error::AppError;
pub use server::serve;
pub use templates::Templates;

/// Largest request body accepted, bytes.
const MAX_REQUEST_BODY: usize = 64 * 1024;

/// What every handler shares.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The station database.
    pub store: Store,
    /// The `[http]` settings the server was started with.
    pub http: Arc<HttpConfig>,
    /// The host names accepted in `Host` and `Origin`, lower case.
    allowed_hosts: Arc<Vec<String>>,
    /// The page templates.
    templates: Arc<Templates>,
    /// The login limiter and whether the listen address is loopback (set it with
    /// [`AppState::listening_on`]; default: loopback).
    pub auth: Arc<auth::AuthState>,
    /// The operator panel's runs (`src/panel/`).
    pub panel: Panel,
}

impl AppState {
    /// The state over `store` with the default `[http]` settings.
    pub fn new(store: Store) -> Self {
        Self::with_config(store, HttpConfig::default())
    }

    /// The state over `store` with `http` settings.
    pub fn with_config(store: Store, http: HttpConfig) -> Self {
        let templates = Templates::load().expect("the embedded templates are valid");
        Self {
            panel: Panel::new(store.clone(), PanelSettings::default()),
            store,
            allowed_hosts: Arc::new(http.hosts()),
            http: Arc::new(http),
            templates: Arc::new(templates),
            auth: Arc::new(auth::AuthState::default()),
        }
    }

    /// The same state with the panel's settings (configurations, terminal prompts).
    pub fn with_panel(mut self, settings: PanelSettings) -> Self {
        self.panel = Panel::new(self.store.clone(), settings);
        self
    }

    /// Whether `host` (a bare, lower-case host name) may be asked for.
    fn allows_host(&self, host: String) -> bool {
        self.allowed_hosts.contains(&host)
    }
}

/// The station's routes over `state`, with every layer: security headers, load shedding and
/// the request timeout (503), the host guard, compression, ETags.
pub fn router(state: AppState) -> Router {
    let http = state.http.clone();
    let routes = Router::new()
        .route("/", get(overview::index))
        .route("/devices", get(overview::devices))
        .route("/devices/{serial}", get(page::device))
        .route("/static/style.css", get(page::style_css))
        .route("/api/devices", get(api::devices))
        .route("/api/devices/{serial}/coefficients", get(api::coefficients))
        .route("/api/devices/{serial}/runs", get(api::runs))
        .route("/api/devices/{serial}/thermal", get(thermal::compensate))
        .route("/api/runs/{id}", get(api::run))
        .route("/api/runs/{id}/noise", get(noise::noise_json))
        .route("/runs/{id}/noise", get(noise::noise_page))
        .route("/runs/{id}/allan/{file}", get(noise::allan_plot))
        .route("/panel", get(panel::page))
        .route("/static/panel.js", get(panel::panel_js))
        .route("/api/panel", get(panel::snapshot))
        .route("/api/panel/runs", post(panel::start))
        .route("/api/panel/runs/{id}/abort", post(panel::abort))
        .route("/api/panel/runs/{id}/answer", post(panel::answer))
        .route("/panel/runs/{id}/prompt/{file}", get(panel::prompt_svg))
        .route("/runs/{id}", get(run_page::run_page))
        .route("/runs/{id}/samples.csv", get(run_page::samples_csv))
        .route("/runs/{id}/segments.csv", get(run_page::segments_csv))
        .route("/runs/{id}/residuals/{file}", get(run_page::residual_plot))
        .route("/devices/{serial}/drift/{file}", get(drift::drift_plot))
        .route("/devices/{serial}/compare", get(drift::compare))
        .route(
            "/devices/{serial}/thermal/{group}/{file}",
            get(thermal::parameter_plot),
        )
        .route("/runs/{id}/certificate", get(certificate::certificate_page))
        .route(
            "/runs/{id}/certificate.pdf",
            get(certificate::certificate_pdf),
        )
        .route(
            "/api/runs/{id}/certificate",
            get(certificate::certificate_json),
        )
        .route("/static/certificate.css", get(certificate::certificate_css))
        .route_layer(from_fn_with_state(state.clone(), auth::read_guard))
        .merge(auth::routes())
        .route(
            "/runs/{id}/certificate/signoff",
            axum::routing::post(certificate::signoff),
        )
        .fallback(api::no_route)
        .method_not_allowed_fallback(api::wrong_method)
        .layer(DefaultBodyLimit::max(MAX_REQUEST_BODY));
    let routes = routes
        .layer(axum::middleware::from_fn(guard::etag))
        .layer(CompressionLayer::new())
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::host_guard,
        ))
        .with_state(state.clone());
    // One in-flight limit and one timeout for the whole station: the routes wrapped once as
    // a service (a `Router::layer` would give every route a limit of its own).
    let limited = ServiceBuilder::new()
        .layer(HandleErrorLayer::new(guard::overloaded))
        .load_shed()
        .concurrency_limit(http.max_in_flight)
        .timeout(Duration::from_millis(http.request_timeout_ms))
        .service(routes);
    // The panel's event stream stays open: outside the in-flight limit and the timeout
    // (bounded by its own stream count), behind the same host guard.
    let streams = Router::new()
        .route("/api/panel/events", get(panel::events))
        .method_not_allowed_fallback(api::wrong_method)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::host_guard,
        ))
        .with_state(state);
    let mut router = streams.fallback_service(limited);
    // Outermost, so that a shed request's 503 carries them too.
    for layer in guard::security_headers() {
        router = router.layer(layer);
    }
    router
}
