//! The accept loop of [`serve`]: hyper's HTTP/1.1 connections over the [`router`](super::router)
//! with the limits a factory network needs.
//!
//! - At most `[http] max_connections` open connections: one beyond it is answered a short
//!   `503` with `Retry-After` and closed at once (an accept that fails, e.g. out of file
//!   descriptors, is logged and retried after a pause instead of ending the server).
//! - A client must send a request's complete headers within `[http] header_read_timeout_ms`
//!   of the connection waiting for one; hyper's timer also runs while a keep-alive
//!   connection waits for its next request, so it is the idle keep-alive timeout too. A slow
//!   or idle client therefore holds a connection for a bounded time.
//! - Each request carries the client's address as axum's `ConnectInfo<SocketAddr>`.
//! - Shutdown: stop accepting, let in-flight requests finish (at most
//!   [`SHUTDOWN_GRACE`]), then return.

use std::sync::Arc;
use std::time::Duration;

use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;

use super::AppState;
use super::error::RETRY_AFTER_S;

/// How long shutdown waits for in-flight requests.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(10);

/// Pause after a failed accept (e.g. EMFILE), so that the loop does not spin.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(100);

/// Largest read buffer of a connection (request line and headers must fit), bytes.
const MAX_HEADER_BYTES: usize = 16 * 1024;

/// Serves [`router`](super::router) on `listener` until `shutdown` is cancelled, then ends
/// the panel's event streams, aborts its runs, lets in-flight requests finish, waits for
/// the runs to be stored and returns.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    if let Ok(address) = listener.local_addr() {
        tracing::info!(%address, "HTTP server listening");
    }
    let http = state.http.clone();
    let panel = state.panel.clone();
    let app = super::router(state);
    let connections = Arc::new(Semaphore::new(http.max_connections));
    let graceful = GracefulShutdown::new();
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(Duration::from_millis(http.header_read_timeout_ms))
        .max_buf_size(MAX_HEADER_BYTES)
        .keep_alive(true);
    loop {
        let (stream, remote) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(error) => {
                    tracing::warn!(%error, "accepting a connection failed; retrying");
                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                    continue;
                }
            },
            () = shutdown.cancelled() => break,
        };
        let Ok(permit) = connections.clone().try_acquire_owned() else {
            refuse(&stream);
            continue;
        };
        let _ = stream.set_nodelay(true);
        let app = app.clone();
        let service = hyper::service::service_fn(move |mut request: hyper::Request<Incoming>| {
            request.extensions_mut().insert(ConnectInfo(remote));
            app.clone().oneshot(request)
        });
        let connection = graceful.watch(builder.serve_connection(TokioIo::new(stream), service));
        tokio::spawn(async move {
            if let Err(error) = connection.await {
                tracing::debug!(%error, %remote, "connection ended with an error");
            }
            drop(permit);
        });
    }
    drop(listener);
    // Event streams end and panel runs are aborted (stored `aborted`) before the wait.
    let runs_stopped = tokio::spawn(async move { panel.shutdown().await });
    tokio::select! {
        () = graceful.shutdown() => {}
        () = tokio::time::sleep(SHUTDOWN_GRACE) => {
            tracing::warn!("HTTP server stopped with requests still in flight");
        }
    }
    if runs_stopped.await.is_err() {
        tracing::warn!("stopping the panel's runs failed");
    }
    tracing::info!("HTTP server stopped");
    Ok(())
}

/// Answers a connection beyond the cap with a `503` and closes it, without waiting on the
/// client (a write that would block is dropped).
fn refuse(stream: &tokio::net::TcpStream) {
    let body = r#"{"error":"the station has too many open connections; retry shortly"}"#;
    let response = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\n\
         retry-after: {RETRY_AFTER_S}\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = stream.try_write(response.as_bytes());
    tracing::warn!("connection refused: too many open connections");
}
