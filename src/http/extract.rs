//! Path parameters validated before a handler runs, rejected as [`AppError::BadRequest`].

use axum::extract::{FromRequestParts, Path, Query};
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
        parse_run_id(&text).map(Self)
    }
}

/// A run id in its one canonical spelling: a positive decimal integer without sign or
/// leading zeros (`+1` and `01` are not aliases of `1`), within `i64`.
pub(super) fn parse_run_id(text: &str) -> Result<i64, AppError> {
    parse_id(text, "run id")
}

/// A positive id in canonical form (digits only, no leading zero), or `400` naming `what`
/// (`run id`, `live run id`, …).
pub(super) fn parse_id(text: &str, what: &str) -> Result<i64, AppError> {
    let canonical = text.bytes().all(|b| b.is_ascii_digit()) && !text.starts_with('0');
    match text.parse::<i64>() {
        Ok(id) if canonical && id > 0 => Ok(id),
        _ => Err(AppError::BadRequest(format!(
            "invalid {what} in the URL: {text:?} is not a positive integer written without sign or leading zeros"
        ))),
    }
}

/// Longest page of a list: `?limit=` above it is refused.
pub(super) const MAX_LIMIT: usize = 200;

/// Page size when `?limit=` is not given.
pub(super) const DEFAULT_LIMIT: usize = 50;

/// `?q=&after=&limit=` of a device list, validated.
#[derive(Debug, Default)]
pub(super) struct ListParams {
    /// The serial prefix searched for (`None`: all devices).
    pub q: Option<String>,
    /// The cursor: the last serial of the previous page.
    pub after: Option<String>,
    /// The page size, 1 ..= [`MAX_LIMIT`].
    pub limit: usize,
}

#[derive(serde::Deserialize)]
struct RawListParams {
    q: Option<String>,
    after: Option<String>,
    limit: Option<String>,
}

impl<S: Send + Sync> FromRequestParts<S> for ListParams {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let Query(raw) = Query::<RawListParams>::from_request_parts(parts, state)
            .await
            .map_err(|e| AppError::BadRequest(format!("invalid query string in the URL: {e}")))?;
        let q = match raw.q.as_deref().map(str::trim) {
            None | Some("") => None,
            Some(prefix) => {
                let allowed = prefix
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
                if !allowed || prefix.len() > SerialNumber::MAX_LEN {
                    return Err(AppError::BadRequest(format!(
                        "invalid ?q={prefix:?} in the URL: a serial prefix is at most {} characters of A-Z a-z 0-9 - _ .",
                        SerialNumber::MAX_LEN
                    )));
                }
                Some(prefix.to_owned())
            }
        };
        let after = match raw.after.as_deref() {
            None | Some("") => None,
            Some(text) => Some(
                SerialNumber::parse(text)
                    .map_err(|e| AppError::BadRequest(format!("invalid ?after= in the URL: {e}")))?
                    .as_str()
                    .to_owned(),
            ),
        };
        let limit = match raw.limit.as_deref() {
            None | Some("") => DEFAULT_LIMIT,
            Some(text) => match text.parse::<usize>() {
                Ok(n) if (1..=MAX_LIMIT).contains(&n) && !text.starts_with(['0', '+']) => n,
                _ => {
                    return Err(AppError::BadRequest(format!(
                        "invalid ?limit={text:?} in the URL: must be an integer in 1..={MAX_LIMIT}"
                    )));
                }
            },
        };
        Ok(Self { q, after, limit })
    }
}
