//! [`AppError`]: how a failed request is answered.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::storage::StorageError;

/// Seconds a client is told to wait (`Retry-After`) when the station is overloaded.
pub const RETRY_AFTER_S: u32 = 1;

/// A failed request, answered as JSON `{"error": "..."}`.
#[derive(Debug)]
pub enum AppError {
    /// 400: the request itself is wrong (e.g. an invalid serial in the URL).
    BadRequest(String),
    /// 403: the request is refused as it stands (e.g. a `Host` not allowed).
    Forbidden(String),
    /// 404: no such device, run or route.
    NotFound(String),
    /// 405: the route exists, the method is not served on it.
    MethodNotAllowed(String),
    /// 503 with `Retry-After`: the station is overloaded or the database is busy; retry.
    Unavailable(String),
    /// 500: the database failed; the details go to the log, not to the client.
    Internal(StorageError),
    /// 500: a page template failed to render (a defect); the details go to the log.
    Template(String),
}

impl From<StorageError> for AppError {
    fn from(error: StorageError) -> Self {
        if error.is_busy() {
            tracing::warn!(error = %error_chain(&error), "database busy: request shed");
            Self::Unavailable("the station database is busy; retry shortly".to_owned())
        } else {
            Self::Internal(error)
        }
    }
}

impl AppError {
    /// The status the error is answered with.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::BadRequest(_) => StatusCode::BAD_REQUEST,
            Self::Forbidden(_) => StatusCode::FORBIDDEN,
            Self::NotFound(_) => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed(_) => StatusCode::METHOD_NOT_ALLOWED,
            Self::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::Internal(_) | Self::Template(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let status = self.status();
        let message = match self {
            Self::BadRequest(message)
            | Self::Forbidden(message)
            | Self::NotFound(message)
            | Self::MethodNotAllowed(message)
            | Self::Unavailable(message) => message,
            Self::Internal(error) => {
                tracing::error!(error = %error_chain(&error), "request failed");
                "internal error (see the station log)".to_owned()
            }
            Self::Template(error) => {
                tracing::error!(%error, "page failed");
                "internal error (see the station log)".to_owned()
            }
        };
        let mut response = (status, Json(serde_json::json!({ "error": message }))).into_response();
        if status == StatusCode::SERVICE_UNAVAILABLE {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_S));
        }
        response
    }
}

/// `error` and its sources, joined with ": ".
fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}
