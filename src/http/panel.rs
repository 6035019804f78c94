//! The operator panel's routes (`src/panel/` holds the runs themselves):
//! - `GET /panel` — the page: the start form (operator and up) and one live card per run;
//! - `GET /static/panel.js` — the page's script (no framework, no build step);
//! - `GET /api/panel` — every live run's view (JSON);
//! - `GET /api/panel/events` — the same as server-sent events: a `snapshot` event at once
//!   and after every change (at most 20 a second), ending when the server shuts down;
//! - `POST /api/panel/runs` — start (`StartRequest` as JSON; operator; `201 {"id": N}`);
//! - `POST /api/panel/runs/{id}/abort` — abort a live run (operator);
//! - `POST /api/panel/runs/{id}/answer` — `{"prompt": SEQ, "answer": "continue" | "repeat" |
//!   "abort"}` (operator);
//! - `GET /panel/runs/{id}/prompt/{seq}.svg` — the drawing of an open position question.
//!
//! Starts, aborts and answers are audited (`panel.start`, `panel.abort`, `panel.answer`).
//! The event stream is routed outside the in-flight limit and request timeout (it is meant
//! to stay open); [`crate::panel::MAX_STREAMS`] streams at once, then `503`.

use std::convert::Infallible;
use std::time::Duration;

use axum::Json;
use axum::extract::rejection::JsonRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use futures_util::stream::{self, Stream};
use serde::Deserialize;
use serde_json::json;

use super::auth::Caller;
use super::{AppError, AppState};
use crate::auth::Role;
use crate::panel::{Answer, PanelError, StartRequest, drawing};
use crate::storage::NewAudit;

/// The page's script, embedded at build time.
const PANEL_JS: &str = include_str!("../../web/static/panel.js");

/// Shortest time between two events of one stream.
const MIN_EVENT_INTERVAL: Duration = Duration::from_millis(50);

impl From<PanelError> for AppError {
    fn from(error: PanelError) -> Self {
        match error {
            PanelError::Invalid(m) => AppError::BadRequest(m),
            PanelError::NotFound(m) => AppError::NotFound(m),
            PanelError::Conflict(m) => AppError::Conflict(m),
        }
    }
}

/// `GET /static/panel.js`
pub(super) async fn panel_js() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/javascript; charset=utf-8"),
            (header::CACHE_CONTROL, "public, max-age=3600"),
        ],
        PANEL_JS,
    )
}

/// The procedures the page offers, with what they do.
const PROCEDURES: [(&str, &str); 5] = [
    ("full", "full — channels, accelerometers and gyros"),
    ("channels", "channels — two-stage channel calibration"),
    (
        "accel",
        "accel — accelerometers (needs a current channel set)",
    ),
    ("gyro", "gyro — gyros (needs a current channel set)"),
    ("noise", "noise — Allan deviation and noise terms"),
];

/// `GET /panel`
pub(super) async fn page(
    State(state): State<AppState>,
    caller: Caller,
) -> Result<Html<String>, AppError> {
    caller.require_read(&state)?;
    let can_start = caller.role().is_some_and(|r| r >= Role::Operator);
    let csrf = match &caller {
        super::auth::Caller::Session(s) => Some(s.csrf_token.clone()),
        _ => None,
    };
    let procedures: Vec<_> = PROCEDURES
        .iter()
        .map(|(value, label)| json!({ "value": value, "label": label }))
        .collect();
    let html = state.templates.render(
        "panel.html",
        json!({
            "can_start": can_start,
            "csrf": csrf,
            "actor": caller.actor(),
            "role": caller.role().map(Role::as_str),
            "boards": state.panel.board_options(),
            "procedures": procedures,
            "configs": state.panel.config_names(),
        }),
    )?;
    Ok(Html(html))
}

/// `GET /api/panel`
pub(super) async fn snapshot(
    State(state): State<AppState>,
    caller: Caller,
) -> Result<Json<serde_json::Value>, AppError> {
    caller.require_read(&state)?;
    Ok(Json(snapshot_json(&state)))
}

fn snapshot_json(state: &AppState) -> serde_json::Value {
    json!({
        "runs": state.panel.snapshot(),
        "now_unix_ms": chrono::Utc::now().timestamp_millis(),
    })
}

/// `GET /api/panel/events`
pub(super) async fn events(
    State(state): State<AppState>,
    caller: Caller,
) -> Result<Response, AppError> {
    caller.require_read(&state)?;
    let permit = state.panel.stream_permit().ok_or_else(|| {
        AppError::Unavailable("too many panel event streams are open; retry shortly".into())
    })?;
    let changes = state.panel.subscribe();
    let closing = state.panel.closing();
    struct Follow {
        state: AppState,
        changes: tokio::sync::watch::Receiver<u64>,
        closing: tokio_util::sync::CancellationToken,
        first: bool,
        _permit: tokio::sync::OwnedSemaphorePermit,
    }
    let follow = Follow {
        state,
        changes,
        closing,
        first: true,
        _permit: permit,
    };
    let stream = stream::unfold(follow, |mut f| async move {
        if !f.first {
            tokio::select! {
                biased;
                () = f.closing.cancelled() => return None,
                _ = tokio::time::sleep(MIN_EVENT_INTERVAL) => {}
            }
            tokio::select! {
                biased;
                () = f.closing.cancelled() => return None,
                changed = f.changes.changed() => changed.ok()?,
            }
        }
        f.first = false;
        f.changes.mark_unchanged();
        let data = snapshot_json(&f.state).to_string();
        let event: Result<Event, Infallible> = Ok(Event::default().event("snapshot").data(data));
        Some((event, f))
    });
    Ok(sse(stream).into_response())
}

fn sse(
    stream: impl Stream<Item = Result<Event, Infallible>> + Send + 'static,
) -> impl IntoResponse {
    (
        [(header::CACHE_CONTROL, "no-store")],
        Sse::new(stream).keep_alive(KeepAlive::default()),
    )
}

/// The audit actor of an operator's post (a session's must carry its CSRF token).
fn operator(caller: &Caller, headers: &HeaderMap) -> Result<String, AppError> {
    caller.require_write(Role::Operator, headers)
}

/// `POST /api/panel/runs`
pub(super) async fn start(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    body: Result<Json<StartRequest>, JsonRejection>,
) -> Result<(StatusCode, Json<serde_json::Value>), AppError> {
    let actor = operator(&caller, &headers)?;
    let Json(request) = body
        .map_err(|e| AppError::BadRequest(format!("invalid start request: {}", e.body_text())))?;
    let id = state.panel.start(&request, &actor)?;
    state
        .store
        .append_audit(
            &NewAudit::new(&actor, "panel.start", request.board.clone()).with_detail(json!({
                "live_id": id,
                "procedure": request.procedure,
                "config": request.config,
                "rig": request.rig,
                "serial": request.serial,
            })),
        )
        .await?;
    Ok((StatusCode::CREATED, Json(json!({ "id": id }))))
}

fn live_id(text: &str) -> Result<u64, AppError> {
    super::extract::parse_id(text, "live run id").map(|id| id.unsigned_abs())
}

/// `POST /api/panel/runs/{id}/abort`
pub(super) async fn abort(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Json<serde_json::Value>, AppError> {
    let actor = operator(&caller, &headers)?;
    let id = live_id(&id)?;
    state.panel.abort(id, &actor)?;
    let board = state.panel.run(id)?.view().board;
    state
        .store
        .append_audit(
            &NewAudit::new(&actor, "panel.abort", board).with_detail(json!({ "live_id": id })),
        )
        .await?;
    Ok(Json(json!({ "id": id, "aborting": true })))
}

/// The body of `POST /api/panel/runs/{id}/answer`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct AnswerBody {
    prompt: u64,
    answer: Answer,
}

/// `POST /api/panel/runs/{id}/answer`
pub(super) async fn answer(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    Path(id): Path<String>,
    body: Result<Json<AnswerBody>, JsonRejection>,
) -> Result<Json<serde_json::Value>, AppError> {
    let actor = operator(&caller, &headers)?;
    let id = live_id(&id)?;
    let Json(body) =
        body.map_err(|e| AppError::BadRequest(format!("invalid answer: {}", e.body_text())))?;
    let condition = state
        .panel
        .run(id)?
        .view()
        .prompt
        .filter(|p| p.seq == body.prompt)
        .map(|p| p.condition);
    state.panel.answer(id, body.prompt, body.answer)?;
    let board = state.panel.run(id)?.view().board;
    state
        .store
        .append_audit(
            &NewAudit::new(&actor, "panel.answer", board).with_detail(json!({
                "live_id": id,
                "prompt": body.prompt,
                "answer": body.answer,
                "condition": condition,
            })),
        )
        .await?;
    Ok(Json(json!({ "id": id, "prompt": body.prompt })))
}

/// `GET /panel/runs/{id}/prompt/{seq}.svg`
pub(super) async fn prompt_svg(
    State(state): State<AppState>,
    caller: Caller,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    caller.require_read(&state)?;
    let id = live_id(&id)?;
    let seq = file
        .strip_suffix(".svg")
        .and_then(|s| live_id(s).ok())
        .ok_or_else(|| AppError::BadRequest(format!("{file:?} is not a prompt drawing (N.svg)")))?;
    let prompt = state
        .panel
        .run(id)?
        .view()
        .prompt
        .filter(|p| p.seq == seq)
        .ok_or_else(|| {
            AppError::NotFound(format!("question {seq} of live run {id} is not open"))
        })?;
    let rows = prompt.c_block_from_ned.ok_or_else(|| {
        AppError::NotFound(format!(
            "question {seq} of live run {id} has no orientation"
        ))
    })?;
    let svg = state.templates.render(
        "block.svg",
        json!({ "d": drawing::drawing(&rows, prompt.condition.clone()) }),
    )?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml"),
            // One question's drawing never changes.
            (header::CACHE_CONTROL, "private, max-age=3600"),
        ],
        svg,
    )
        .into_response())
}
