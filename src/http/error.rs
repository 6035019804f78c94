//! [`AppError`]: how a failed request is answered.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use crate::storage::StorageError;

/// A failed request, answered as JSON `{"error": "..."}`.
#[derive(Debug)]
pub enum AppError {
    /// 400: the request itself is wrong (e.g. an invalid serial in the URL).
    BadRequest(String),
    /// 401 + `WWW-Authenticate: Bearer`: the caller is not authenticated (anonymous where
    /// anonymous clients may not go, or a wrong or revoked token).
    Unauthorized(String),
    /// 403: the caller is authenticated but its role is too low, or a form post failed its
    /// CSRF or `Origin` check.
    Forbidden(String),
    /// 404: no such device, run or route.
    NotFound(String),
    /// 429 + `Retry-After`: too many failed logins; try again after `retry_after_s`.
    TooManyRequests {
        /// What is refused, and why.
        message: String,
        /// Seconds until the next attempt may be made.
        retry_after_s: u64,
    },
    /// 500: the database failed; the details go to the log, not to the client.
    Internal(StorageError),
    /// 500: hashing or the OS random number generator failed; details only in the log.
    Auth(crate::auth::AuthError),
    /// 500: a page's template failed to render; details only in the log.
    Template(minijinja::Error),
}

impl From<crate::auth::AuthError> for AppError {
    fn from(error: crate::auth::AuthError) -> Self {
        Self::Auth(error)
    }
}

impl From<StorageError> for AppError {
    fn from(error: StorageError) -> Self {
        Self::Internal(error)
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let (status, message) = match self {
            Self::BadRequest(message) => (StatusCode::BAD_REQUEST, message),
            Self::Unauthorized(message) => {
                let body = Json(serde_json::json!({ "error": message }));
                let challenge = [(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"))];
                return (StatusCode::UNAUTHORIZED, challenge, body).into_response();
            }
            Self::Forbidden(message) => (StatusCode::FORBIDDEN, message),
            Self::NotFound(message) => (StatusCode::NOT_FOUND, message),
            Self::TooManyRequests {
                message,
                retry_after_s,
            } => {
                let body = Json(serde_json::json!({ "error": message }));
                let retry = [(header::RETRY_AFTER, HeaderValue::from(retry_after_s))];
                return (StatusCode::TOO_MANY_REQUESTS, retry, body).into_response();
            }
            Self::Template(error) => {
                tracing::error!(error = %error_chain(&error), "rendering a page failed");
                (
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "internal error (see the station log)".to_owned(),
                )
            }
            Self::Auth(error) => {
                tracing::error!(error = %error_chain(&error), "request failed");
                (
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "internal error (see the station log)".to_owned(),
                )
            }
            Self::Internal(error) => {
                tracing::error!(error = %error_chain(&error), "request failed");
                (
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "internal error (see the station log)".to_owned(),
                )
            }
        };
        (status, Json(serde_json::json!({ "error": message }))).into_response()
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
