//! The routes behind roles: device notes (read; write as operator), the audit log
//! (engineer), and who the caller is.

use axum::Json;
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode};
use serde::{Deserialize, Serialize};

use super::Caller;
use crate::auth::Role;
use crate::http::api::unknown_device;
use crate::http::extract::SerialParam;
use crate::http::{AppError, AppState};
use crate::storage::{AuditEntry, DeviceNote, MAX_NOTE_BYTES, StorageError};

/// Audit rows per page when `limit` is not given.
const DEFAULT_AUDIT_LIMIT: u32 = 100;

/// Most audit rows per page.
const MAX_AUDIT_LIMIT: u32 = 1000;

/// `GET /api/session`: the caller's actor and role (null when anonymous), a session's CSRF
/// token and expiry, and whether anonymous reads are on.
pub(super) async fn session(
    State(state): State<AppState>,
    caller: Caller,
) -> Json<serde_json::Value> {
    let (csrf_token, expires_at) = match &caller {
        Caller::Session(session) => (
            Some(session.csrf_token.clone()),
            Some(session.expires_at.clone()),
        ),
        _ => (None, None),
    };
    Json(serde_json::json!({
        "actor": caller.actor(),
        "role": caller.role().map(Role::as_str),
        "csrf_token": csrf_token,
        "expires_at": expires_at,
        "anonymous_read": state.anonymous_read(),
    }))
}

/// `GET /api/devices/{serial}/notes`: oldest first.
pub(super) async fn list_notes(
    State(state): State<AppState>,
    caller: Caller,
    SerialParam(serial): SerialParam,
) -> Result<Json<Vec<DeviceNote>>, AppError> {
    caller.require_read(&state)?;
    let Some(stored) = state.store.stored_serial(&serial).await? else {
        return Err(unknown_device(&serial));
    };
    Ok(Json(state.store.device_notes(&stored).await?))
}

/// The body of `POST /api/devices/{serial}/notes`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct NoteBody {
    text: String,
}

/// `POST /api/devices/{serial}/notes` (`{"text": "..."}`, operator and up): `201` with the
/// stored note.
pub(super) async fn add_note(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    SerialParam(serial): SerialParam,
    body: Result<Json<NoteBody>, JsonRejection>,
) -> Result<(StatusCode, Json<DeviceNote>), AppError> {
    let actor = caller.require_write(Role::Operator, &headers)?;
    let Json(body) =
        body.map_err(|e| AppError::BadRequest(format!("invalid note: {}", e.body_text())))?;
    if body.text.trim().is_empty() || body.text.len() > MAX_NOTE_BYTES {
        return Err(AppError::BadRequest(format!(
            "invalid note: {} bytes; a note has 1 to {MAX_NOTE_BYTES} bytes and is not blank",
            body.text.len()
        )));
    }
    // Serial identity ignores case: the note goes to the device as stored.
    let serial = state.store.stored_serial(&serial).await?.unwrap_or(serial);
    match state
        .store
        .add_device_note(&serial, &body.text, &actor)
        .await
    {
        Ok(note) => Ok((StatusCode::CREATED, Json(note))),
        Err(StorageError::UnknownDevice { serial }) => Err(unknown_device(&serial)),
        Err(e) => Err(e.into()),
    }
}

/// The query of `GET /api/audit`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct AuditQuery {
    after: Option<i64>,
    limit: Option<u32>,
}

/// One page of the audit log.
#[derive(Debug, Serialize)]
pub(super) struct AuditPage {
    entries: Vec<AuditEntry>,
    /// The `after` of the next page; null on the last one.
    next_after: Option<i64>,
}

/// `GET /api/audit?after=ID&limit=N` (engineer): rows with id > `after`, oldest first.
pub(super) async fn audit(
    State(state): State<AppState>,
    caller: Caller,
    query: Result<Query<AuditQuery>, QueryRejection>,
) -> Result<Json<AuditPage>, AppError> {
    caller.require(Role::Engineer)?;
    let Query(query) = query
        .map_err(|e| AppError::BadRequest(format!("invalid audit query: {}", e.body_text())))?;
    let limit = query.limit.unwrap_or(DEFAULT_AUDIT_LIMIT);
    if !(1..=MAX_AUDIT_LIMIT).contains(&limit) {
        return Err(AppError::BadRequest(format!(
            "invalid audit query: limit must be 1 to {MAX_AUDIT_LIMIT}"
        )));
    }
    let entries = state.store.audit(query.after.unwrap_or(0), limit).await?;
    let full = entries.len() == limit as usize;
    let next_after = entries.last().filter(|_| full).map(|e| e.id);
    Ok(Json(AuditPage {
        entries,
        next_after,
    }))
}
