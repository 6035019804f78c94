//! [`AppError`]: how a failed request is answered.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

use crate::storage::StorageError;

/// A failed request, answered as JSON `{"error": "..."}`.
#[derive(Debug)]
pub enum AppError {
    /// 400: the request itself is wrong (e.g. an invalid serial in the URL).
    BadRequest(String),
    /// 404: no such device, run or route.
    NotFound(String),
    /// 500: the database failed; the details go to the log, not to the client.
    Internal(StorageError),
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
            Self::NotFound(message) => (StatusCode::NOT_FOUND, message),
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
