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
//! - `GET /api/runs/{id}/noise` — `Vec<NoiseChannelView>` of a noise run;
//! - `GET /runs/{id}/noise` — a noise run's plots and terms (HTML);
//! - `GET /runs/{id}/allan/{channel}.svg` — one channel's Allan-deviation plot (SVG).
//! - `GET /runs/{id}/certificate`, `GET /runs/{id}/certificate.pdf`,
//!   `GET /api/runs/{id}/certificate` — a passed run's calibration certificate (HTML for
//!   print, PDF, JSON), `POST /runs/{id}/certificate/signoff` — an engineer authorizes it
//!   (`certificate.rs`); `GET /static/certificate.css` — its print style sheet.
//!
//! Errors are JSON `{"error": "..."}` with status 400 (bad serial, run id or query in the
//! URL), 403 (a `Host` or `Origin` not allowed), 404 (unknown device, run or route), 405
//! (a method the route does not serve), 503 + `Retry-After` (overloaded: too many requests
//! in flight, a request past its time, the database busy) or 500 (details only in the
//! log). How the server bounds its work and what it sends: `docs/http.md`.

mod api;
pub mod auth;
mod certificate;
mod error;
mod extract;
mod guard;
mod noise;
mod overview;
mod page;
mod plot;
mod sensors;
mod server;
mod templates;

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::error_handling::HandleErrorLayer;
use axum::extract::DefaultBodyLimit;
use axum::middleware::from_fn_with_state;
use axum::routing::get;
use tower::ServiceBuilder;
use tower_http::compression::CompressionLayer;

use crate::config::HttpConfig;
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
            store,
            allowed_hosts: Arc::new(http.hosts()),
            http: Arc::new(http),
            templates: Arc::new(templates),
            auth: Arc::new(auth::AuthState::default()),
        }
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
        .route("/api/runs/{id}", get(api::run))
        .route("/api/runs/{id}/noise", get(noise::noise_json))
        .route("/runs/{id}/noise", get(noise::noise_page))
        .route("/runs/{id}/allan/{file}", get(noise::allan_plot))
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
        .with_state(state);
    // One in-flight limit and one timeout for the whole station: the routes wrapped once as
    // a service (a `Router::layer` would give every route a limit of its own).
    let limited = ServiceBuilder::new()
        .layer(HandleErrorLayer::new(guard::overloaded))
        .load_shed()
        .concurrency_limit(http.max_in_flight)
        .timeout(Duration::from_millis(http.request_timeout_ms))
        .service(routes);
    let mut router = Router::new().fallback_service(limited);
    // Outermost, so that a shed request's 503 carries them too.
    for layer in guard::security_headers() {
        router = router.layer(layer);
    }
    router
}
