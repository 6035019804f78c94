//! Path parameters validated before a handler runs, rejected as [`AppError::BadRequest`].

use axum::extract::{FromRequestParts, Path};
use axum::http::request::Parts;
use strapcal_drivers::SerialNumber;

use super::AppError;

/// The `{serial}` of the route, validated as a [`SerialNumber`].
pub(super) struct SerialParam(pub SerialNumber);

impl<S: Send + Sync> FromRequestParts<S> for SerialParam {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let Path(text) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|e| AppError::BadRequest(format!("invalid serial in the URL: {e}")))?;
        SerialNumber::parse(&text)
            .map(Self)
            .map_err(|e| AppError::BadRequest(format!("invalid serial in the URL: {e}")))
    }
}

/// The `{id}` of the route, validated as a run id.
pub(super) struct RunIdParam(pub i64);

impl<S: Send + Sync> FromRequestParts<S> for RunIdParam {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let Path(text) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|e| AppError::BadRequest(format!("invalid run id in the URL: {e}")))?;
        match text.parse::<i64>() {
            Ok(id) if id > 0 => Ok(Self(id)),
            _ => Err(AppError::BadRequest(format!(
                "invalid run id in the URL: {text:?} is not a positive integer"
            ))),
        }
    }
}
