//! The station's HTTP server: a small server-rendered overview page and a read-only JSON API
//! over the [`Store`](crate::storage::Store).
//!
//! Routes:
//! - `GET /` — devices with their current coefficients and recent runs (HTML);
//! - `GET /devices/{serial}` — one device with its whole run history and its current
//!   accelerometer and gyro sets (HTML);
//! - `GET /static/style.css` — the page's style sheet;
//! - `GET /api/devices` — `Vec<DeviceSummary>`;
//! - `GET /api/devices/{serial}/coefficients` — `CoefficientsView` (channel, accelerometer
//!   and gyro sets);
//! - `GET /api/devices/{serial}/runs` — `Vec<RunSummary>`, newest first;
//! - `GET /api/runs/{id}` — `RunDetail`;
//! - `GET /api/runs/{id}/noise` — `Vec<NoiseChannelView>` of a noise run;
//! - `GET /runs/{id}/noise` — a noise run's plots and terms (HTML);
//! - `GET /runs/{id}/allan/{channel}.svg` — one channel's Allan-deviation plot (SVG).
//!
//! Errors are JSON `{"error": "..."}` with status 400 (bad serial or run id in the URL),
//! 404 (unknown device, run or route) or 500 (details only in the log).

mod api;
pub mod auth;
mod error;
mod extract;
mod noise;
mod page;
mod plot;
mod sensors;

use axum::Router;
use axum::middleware::from_fn_with_state;
use axum::routing::get;
use tokio_util::sync::CancellationToken;

use std::sync::Arc;

use crate::config::HttpConfig;
use crate::storage::Store;

pub use error::AppError;

/// What every handler shares.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The station database.
    pub store: Store,
    /// The `[http]` settings the server was started with.
    pub http: Arc<HttpConfig>,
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
        Self {
            store,
            http: Arc::new(http),
            auth: Arc::new(auth::AuthState::default()),
        }
    }
}

/// The station's routes over `state`.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(page::index))
        .route("/devices/{serial}", get(page::device))
        .route("/static/style.css", get(page::style_css))
        .route("/api/devices", get(api::devices))
        .route("/api/devices/{serial}/coefficients", get(api::coefficients))
        .route("/api/devices/{serial}/runs", get(api::runs))
        .route("/api/runs/{id}", get(api::run))
        .route("/api/runs/{id}/noise", get(noise::noise_json))
        .route("/runs/{id}/noise", get(noise::noise_page))
        .route("/runs/{id}/allan/{file}", get(noise::allan_plot))
        .route_layer(from_fn_with_state(state.clone(), auth::read_guard))
        .merge(auth::routes())
        .fallback(api::no_route)
        .with_state(state)
}

/// Serves [`router`] on `listener` until `shutdown` is cancelled, then lets in-flight requests
/// finish and returns.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    if let Ok(address) = listener.local_addr() {
        tracing::info!(%address, "HTTP server listening");
    }
    let app = router(state).into_make_service_with_connect_info::<std::net::SocketAddr>();
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown.cancelled_owned())
        .await?;
    tracing::info!("HTTP server stopped");
    Ok(())
}
