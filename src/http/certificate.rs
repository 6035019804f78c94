//! The calibration certificate of a passed run over HTTP (issue 12, item 6): the page for
//! print, the PDF, the JSON, and the engineer's sign-off.
//!
//! - `GET /runs/{id}/certificate` — HTML (`web/templates/certificate.html`, print CSS in
//!   `web/certificate.css`), with the sign-off form for an engineer's session;
//! - `GET /runs/{id}/certificate.pdf` — `application/pdf`, as an attachment
//!   `strapcal-<serial>-run<id>.pdf`;
//! - `GET /api/runs/{id}/certificate` — the [`Certificate`] as JSON (with `sha256`);
//! - `POST /runs/{id}/certificate/signoff` — engineer only: a form post with the session's
//!   `csrf` field, or JSON (`{}` or `{"sha256": "…"}`) with `X-CSRF-Token` from a session or
//!   from a token caller (no CSRF). `303` to the page for a form, `200` + the sign-off for
//!   JSON; `409` when already signed or when the `sha256` sent is not the stored sets' hash.
//!
//! A run that is running has no certificate yet (`409`); a failed, aborted or interrupted run
//! and a noise run never have one (`404`); the error says why.

use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{Html, IntoResponse, Redirect, Response};
use serde::Deserialize;
use serde_json::json;

use super::auth::{CSRF_HEADER, Caller, check_csrf, check_origin};
use super::extract::RunIdParam;
use super::{AppError, AppState};
use crate::auth::Role;
use crate::certificate::{self, Certificate, DeviceFacts, NoCertificate};
use crate::storage::{RunStatus, SignOffOutcome};

/// The certificate's print style sheet, embedded at build time.
const CERTIFICATE_CSS: &str = include_str!("../../web/certificate.css");

/// `GET /static/certificate.css`
pub(super) async fn certificate_css() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/css; charset=utf-8"),
            (header::CACHE_CONTROL, "public, max-age=3600"),
        ],
        CERTIFICATE_CSS,
    )
}

/// Either an [`AppError`] or a `409` (the certificate's state forbids the request).
pub(super) enum CertError {
    App(AppError),
    Conflict(String),
}

impl From<AppError> for CertError {
    fn from(e: AppError) -> Self {
        Self::App(e)
    }
}

impl From<crate::storage::StorageError> for CertError {
    fn from(e: crate::storage::StorageError) -> Self {
        Self::App(e.into())
    }
}

impl IntoResponse for CertError {
    fn into_response(self) -> Response {
        match self {
            Self::App(e) => e.into_response(),
            Self::Conflict(message) => {
                (StatusCode::CONFLICT, Json(json!({ "error": message }))).into_response()
            }
        }
    }
}

/// The certificate of run `run_id`, or why there is none.
async fn load(state: &AppState, run_id: i64) -> Result<Certificate, CertError> {
    let detail = state
        .store
        .run_detail(run_id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("no run with id {run_id}")))?;
    let refused = |why: NoCertificate| match &why {
        NoCertificate::NotPassed {
            status: RunStatus::Running,
            ..
        } => CertError::Conflict(format!("run {run_id}: {why} (it is still running)")),
        _ => CertError::App(AppError::NotFound(format!("run {run_id}: {why}"))),
    };
    // Refused before any further query when the run cannot have one.
    certificate::build(&detail, &DeviceFacts::default(), None).map_err(refused)?;
    let device = state.store.device(&detail.run.serial).await?;
    let facts = DeviceFacts {
        firmware_version: device.map(|d| d.firmware_version),
        sensor_set_ids: state.store.run_sensor_set_ids(run_id).await?,
        acceptance: state.store.latest_acceptance(&detail.run.serial).await?,
    };
    let signoff = state.store.certificate_signoff(run_id).await?;
    certificate::build(&detail, &facts, signoff).map_err(refused)
}

/// `GET /api/runs/{id}/certificate`
pub(super) async fn certificate_json(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Json<Certificate>, CertError> {
    Ok(Json(load(&state, run_id).await?))
}

/// `GET /runs/{id}/certificate`
pub(super) async fn certificate_page(
    State(state): State<AppState>,
    caller: Caller,
    RunIdParam(run_id): RunIdParam,
) -> Result<Response, CertError> {
    let cert = load(&state, run_id).await?;
    // The form is offered to an engineer's session (a token signs with the JSON post).
    let csrf = match &caller {
        Caller::Session(session) if session.role >= Role::Engineer => {
            Some(session.csrf_token.clone())
        }
        _ => None,
    };
    let html = state.templates.render(
        "certificate.html",
        json!({
            "c": cert,
            "run_id": run_id,
            "csrf": csrf,
            "signed": cert.authorization.signoff.is_some(),
            "actor": caller.actor(),
        }),
    )?;
    Ok(Html(html).into_response())
}

/// `GET /runs/{id}/certificate.pdf`
pub(super) async fn certificate_pdf(
    State(state): State<AppState>,
    RunIdParam(run_id): RunIdParam,
) -> Result<Response, CertError> {
    let cert = load(&state, run_id).await?;
    let filename = format!("strapcal-{}-run{run_id}.pdf", cert.device.serial);
    let bytes = tokio::task::spawn_blocking(move || certificate::pdf::render(&cert))
        .await
        .map_err(|e| AppError::Template(format!("rendering the certificate PDF: {e}")))?;
    let disposition = HeaderValue::try_from(format!("attachment; filename=\"{filename}\""))
        .map_err(|e| AppError::Template(format!("the PDF file name: {e}")))?;
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/pdf"),
            ),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    )
        .into_response())
}

/// The sign-off's fields (form or JSON).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SignOffBody {
    /// The session's CSRF token (forms; JSON posts send `X-CSRF-Token`).
    #[serde(default)]
    csrf: Option<String>,
    /// The hash the signer saw; refused (`409`) if it is not the stored sets' hash now.
    #[serde(default)]
    sha256: Option<String>,
}

/// `POST /runs/{id}/certificate/signoff`
pub(super) async fn signoff(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    RunIdParam(run_id): RunIdParam,
    body: Bytes,
) -> Result<Response, CertError> {
    let actor = caller.require(Role::Engineer)?;
    let is_form = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/x-www-form-urlencoded"));
    let fields: SignOffBody = if is_form {
        serde_urlencoded_form(&body)?
    } else if body.iter().all(u8::is_ascii_whitespace) {
        SignOffBody::default()
    } else {
        serde_json::from_slice(&body)
            .map_err(|e| AppError::BadRequest(format!("invalid sign-off JSON: {e}")))?
    };
    if let Caller::Session(session) = &caller {
        check_origin(&headers)?;
        let header_token = headers
            .get(CSRF_HEADER)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let sent = fields.csrf.as_deref().unwrap_or(header_token);
        check_csrf(sent, &session.csrf_token)?;
    }
    let cert = load(&state, run_id).await?;
    if let Some(seen) = &fields.sha256
        && !seen.eq_ignore_ascii_case(&cert.sha256)
    {
        return Err(CertError::Conflict(format!(
            "the stored sets of run {run_id} hash to {}, not to the {seen} sent: reload the \
             certificate before signing",
            cert.sha256
        )));
    }
    if cert.authorization.signoff.is_some() {
        return Err(already_signed(&cert));
    }
    match state
        .store
        .sign_certificate(run_id, &cert.number, &cert.sha256, &actor)
        .await?
    {
        SignOffOutcome::Signed(signed) if is_form => {
            let _ = signed;
            Ok(Redirect::to(&format!("/runs/{run_id}/certificate")).into_response())
        }
        SignOffOutcome::Signed(signed) => Ok(Json(signed).into_response()),
        SignOffOutcome::AlreadySigned(_) => Err(already_signed(&cert)),
    }
}

fn already_signed(cert: &Certificate) -> CertError {
    let by = cert
        .authorization
        .signoff
        .as_ref()
        .map(|s| format!(" by {} at {}", s.signed_by, s.signed_at))
        .unwrap_or_default();
    CertError::Conflict(format!(
        "certificate {} is already signed off{by}; a certificate is authorized once",
        cert.number
    ))
}

/// A form body's fields.
fn serde_urlencoded_form(body: &[u8]) -> Result<SignOffBody, AppError> {
    serde_urlencoded::from_bytes(body)
        .map_err(|e| AppError::BadRequest(format!("invalid sign-off form: {e}")))
}
