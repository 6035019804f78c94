//! [`AppError`]: how a failed request is answered.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::storage::StorageError;

/// Seconds a client is told to wait (`Retry-After`) when the station is overloaded.
pub const RETRY_AFTER_S: u32 = 1;

/// What the client is told of a server-side failure; the details go to the log.
const INTERNAL: &str = "internal error (see the station log)";

/// A failed request, answered as JSON `{"error": "..."}`.
#[derive(Debug)]
pub enum AppError {
    /// 400: the request itself is wrong (e.g. an invalid serial in the URL).
    BadRequest(String),
    /// 401 + `WWW-Authenticate: Bearer`: the caller is not authenticated (anonymous where
    /// anonymous clients may not go, or a wrong or revoked token).
    Unauthorized(String),
    /// 403: refused as it stands: a `Host` or `Origin` not allowed, a role too low, or a
    /// form post that failed its CSRF or `Origin` check.
    Forbidden(String),
    /// 404: no such device, run or route.
    NotFound(String),
    /// 405: the route exists, the method is not served on it.
    MethodNotAllowed(String),
    /// 409: it cannot be done in the current state (a board already running, a question
    /// already answered).
    Conflict(String),
    /// 429 + `Retry-After`: too many failed logins; try again after `retry_after_s`.
    TooManyRequests {
        /// What is refused, and why.
        message: String,
        /// Seconds until the next attempt may be made.
        retry_after_s: u64,
    },
    /// 503 + `Retry-After`: the station is overloaded or the database is busy; retry.
    Unavailable(String),
    /// 500: the database failed.
    Internal(StorageError),
    /// 500: hashing or the OS random number generator failed.
    Auth(crate::auth::AuthError),
    /// 500: a page template failed to render (a defect).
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

impl From<crate::auth::AuthError> for AppError {
    fn from(error: crate::auth::AuthError) -> Self {
        Self::Auth(error)
    }
}

impl AppError {
    /// The status the error is answered with.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::BadRequest(_) => StatusCode::BAD_REQUEST,
            Self::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            Self::Forbidden(_) => StatusCode::FORBIDDEN,
            Self::NotFound(_) => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed(_) => StatusCode::METHOD_NOT_ALLOWED,
            Self::Conflict(_) => StatusCode::CONFLICT,
            Self::TooManyRequests { .. } => StatusCode::TOO_MANY_REQUESTS,
            Self::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::Internal(_) | Self::Auth(_) | Self::Template(_) => {
                StatusCode::INTERNAL_SERVER_ERROR
            }
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let status = self.status();
        let mut retry_after = None;
        let message = match self {
            Self::BadRequest(message)
            | Self::Unauthorized(message)
            | Self::Forbidden(message)
            | Self::NotFound(message)
            | Self::MethodNotAllowed(message)
            | Self::Conflict(message) => message,
            Self::TooManyRequests {
                message,
                retry_after_s,
            } => {
                retry_after = Some(HeaderValue::from(retry_after_s));
                message
            }
            Self::Unavailable(message) => {
                retry_after = Some(HeaderValue::from(RETRY_AFTER_S));
                message
            }
            Self::Internal(error) => {
                tracing::error!(error = %error_chain(&error), "request failed");
                INTERNAL.to_owned()
            }
            Self::Auth(error) => {
                tracing::error!(error = %error_chain(&error), "request failed");
                INTERNAL.to_owned()
            }
            Self::Template(error) => {
                tracing::error!(%error, "rendering a page failed");
                INTERNAL.to_owned()
            }
        };
        let mut response = (status, Json(serde_json::json!({ "error": message }))).into_response();
        let headers = response.headers_mut();
        if let Some(value) = retry_after {
            headers.insert(header::RETRY_AFTER, value);
        }
        if status == StatusCode::UNAUTHORIZED {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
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
