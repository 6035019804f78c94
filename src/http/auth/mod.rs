//! Who is calling: the [`Caller`] extractor (anonymous, a login session's cookie, or an API
//! token), role checks, the anonymous-read guard, and the auth routes.
//!
//! Routes ([`routes`]):
//! - `GET /login`, `POST /login`, `POST /logout` — the login form and the session cookie
//!   (`login.rs`);
//! - `GET /api/session` — who the caller is, and a session's CSRF token;
//! - `GET /api/devices/{serial}/notes` (a read), `POST /api/devices/{serial}/notes`
//!   (operator and up) — device notes, the first route behind a role (`notes.rs`);
//! - `GET /api/audit?after=&limit=` — the audit log (engineer).
//!
//! A token is `Authorization: Bearer sct_<id>_<secret>`; a wrong, malformed or revoked one
//! is `401` on every route. A session is the `strapcal_session` cookie; an unknown or
//! expired one is simply anonymous. A session's posts carry its CSRF token (the form field
//! `csrf` or the header `X-CSRF-Token`); a token's need none (no browser sends it by
//! itself). See `docs/http.md`, "Users, roles and tokens".

mod limit;
mod login;
mod notes;

use std::net::{IpAddr, SocketAddr};

use axum::Router;
use axum::extract::{ConnectInfo, FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::{get, post};

use super::{AppError, AppState};
use crate::auth::{self, Role};

pub use limit::LoginLimiter;

/// The name of the session cookie.
pub const SESSION_COOKIE: &str = "strapcal_session";

/// The header a session's JSON posts carry their CSRF token in.
pub const CSRF_HEADER: &str = "x-csrf-token";

/// Authentication state every request shares: the login limiter and where the server
/// listens.
#[derive(Debug, Default)]
pub struct AuthState {
    /// Failed logins per client IP and per user name.
    pub limiter: LoginLimiter,
    /// The listen address is not loopback (so anonymous reads are off unless
    /// `[http] anonymous_read = true`).
    pub non_loopback: bool,
}

impl AppState {
    /// The same state for a server listening on `address`: anonymous reads default to off
    /// when it is not a loopback address. Starts a fresh default login limiter (call it
    /// before [`AppState::with_login_limiter`]).
    pub fn listening_on(mut self, address: SocketAddr) -> Self {
        self.auth = std::sync::Arc::new(AuthState {
            limiter: LoginLimiter::default(),
            non_loopback: !address.ip().is_loopback(),
        });
        self
    }

    /// The same state with `limiter` counting failed logins.
    pub fn with_login_limiter(mut self, limiter: LoginLimiter) -> Self {
        self.auth = std::sync::Arc::new(AuthState {
            limiter,
            non_loopback: self.auth.non_loopback,
        });
        self
    }

    /// May anonymous clients read? `[http] anonymous_read`, or when unset: yes on loopback.
    pub fn anonymous_read(&self) -> bool {
        self.http.anonymous_read.unwrap_or(!self.auth.non_loopback)
    }
}

/// The auth routes, to be merged into the station's router.
pub(crate) fn routes() -> Router<AppState> {
    Router::new()
        .route("/login", get(login::login_page).post(login::login))
        .route("/logout", post(login::logout))
        .route("/api/session", get(notes::session))
        .route(
            "/api/devices/{serial}/notes",
            get(notes::list_notes).post(notes::add_note),
        )
        .route("/api/audit", get(notes::audit))
}

/// Middleware for read routes: refuses anonymous callers when anonymous reads are off
/// (`401` JSON on `/api/…`, a redirect to `/login` for pages; `/static/…` stays open), and
/// a wrong token everywhere. Apply with `route_layer(middleware::from_fn_with_state(state,
/// read_guard))`.
pub(crate) async fn read_guard(
    State(state): State<AppState>,
    caller: Caller,
    request: Request,
    next: Next,
) -> Response {
    let path = request.uri().path();
    if matches!(caller, Caller::Anonymous)
        && !state.anonymous_read()
        && !path.starts_with("/static/")
    {
        if path.starts_with("/api/") {
            return anonymous_refused().into_response();
        }
        return Redirect::to("/login").into_response();
    }
    next.run(request).await
}

/// The 401 of an anonymous caller where anonymous clients may not go.
fn anonymous_refused() -> AppError {
    AppError::Unauthorized(
        "not authenticated: log in at /login or send Authorization: Bearer <token>".to_owned(),
    )
}

/// A logged-in user's session.
#[derive(Debug, Clone)]
pub struct SessionCaller {
    /// The user.
    pub user: String,
    /// The user's role.
    pub role: Role,
    /// The session's synchronizer CSRF token.
    pub csrf_token: String,
    /// The session's expiry (RFC 3339 UTC).
    pub expires_at: String,
    /// SHA-256 of the session id (the key of the `sessions` row).
    id_hash: [u8; 32],
}

/// Who sent the request.
#[derive(Debug, Clone)]
pub enum Caller {
    /// Nobody in particular: no token, no (live) session.
    Anonymous,
    /// A user through the session cookie.
    Session(SessionCaller),
    /// A machine through an API token.
    Token {
        /// The token's row id.
        id: i64,
        /// The token's role.
        role: Role,
    },
}

impl Caller {
    /// The audit actor: `user:<name>` or `token:<id>`; `None` when anonymous.
    pub fn actor(&self) -> Option<String> {
        match self {
            Caller::Anonymous => None,
            Caller::Session(session) => Some(format!("user:{}", session.user)),
            Caller::Token { id, .. } => Some(format!("token:{id}")),
        }
    }

    /// The caller's role; `None` when anonymous.
    pub fn role(&self) -> Option<Role> {
        match self {
            Caller::Anonymous => None,
            Caller::Session(session) => Some(session.role),
            Caller::Token { role, .. } => Some(*role),
        }
    }

    /// `Ok` with the audit actor if the caller has at least `role`: `401` when anonymous,
    /// `403` when the role is too low.
    pub fn require(&self, role: Role) -> Result<String, AppError> {
        match (self.role(), self.actor()) {
            (Some(have), Some(actor)) if have >= role => Ok(actor),
            (Some(have), Some(actor)) => Err(AppError::Forbidden(format!(
                "{actor} is a {have}; this needs the role {role} or higher"
            ))),
            _ => Err(anonymous_refused()),
        }
    }

    /// `Ok` if the caller may read: authenticated, or anonymous where anonymous reads are on.
    pub fn require_read(&self, state: &AppState) -> Result<(), AppError> {
        match self {
            Caller::Anonymous if !state.anonymous_read() => Err(anonymous_refused()),
            _ => Ok(()),
        }
    }

    /// [`Caller::require`] for a mutation sent with `headers`: a session's request must also
    /// pass the `Origin` check and carry its CSRF token in `X-CSRF-Token`.
    pub fn require_write(&self, role: Role, headers: &HeaderMap) -> Result<String, AppError> {
        let actor = self.require(role)?;
        if let Caller::Session(session) = self {
            check_origin(headers)?;
            let sent = headers
                .get(CSRF_HEADER)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("");
            check_csrf(sent, &session.csrf_token)?;
        }
        Ok(actor)
    }
}

impl FromRequestParts<AppState> for Caller {
    type Rejection = AppError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        if let Some(value) = parts.headers.get(header::AUTHORIZATION) {
            // The scheme is case-insensitive (RFC 9110 §11.1).
            let token = value
                .to_str()
                .ok()
                .and_then(|v| v.split_once(' '))
                .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
                .map(|(_, token)| token.trim());
            return match token {
                Some(token) => token_caller(state, token).await,
                None => Err(AppError::Unauthorized(
                    "the Authorization header must be `Bearer <token>`".to_owned(),
                )),
            };
        }
        let Some(session_id) = cookie(&parts.headers, SESSION_COOKIE) else {
            return Ok(Caller::Anonymous);
        };
        let id_hash = auth::sha256(session_id.as_bytes());
        Ok(match state.store.find_session(&id_hash).await? {
            Some(record) => Caller::Session(SessionCaller {
                user: record.user_name,
                role: record.role,
                csrf_token: record.csrf_token,
                expires_at: record.expires_at,
                id_hash,
            }),
            None => Caller::Anonymous,
        })
    }
}

/// The caller of `token`, or `401`.
async fn token_caller(state: &AppState, token: &str) -> Result<Caller, AppError> {
    let refused = || AppError::Unauthorized("invalid or revoked API token".to_owned());
    let (id, secret) = auth::parse_token(token).ok_or_else(refused)?;
    let (role, stored_hash) = state.store.find_live_token(id).await?.ok_or_else(refused)?;
    if auth::constant_time_eq(&auth::sha256(secret.as_bytes()), &stored_hash) {
        Ok(Caller::Token { id, role })
    } else {
        Err(refused())
    }
}

/// The value of cookie `name` in the request's `Cookie` headers.
pub(crate) fn cookie<'h>(headers: &'h HeaderMap, name: &str) -> Option<&'h str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|value| value.to_str().ok())
        .flat_map(|value| value.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(key, _)| *key == name)
        .map(|(_, value)| value.trim())
        .filter(|value| !value.is_empty())
}

/// `403` unless `sent` equals `expected` (constant time; an empty `sent` never matches).
pub(crate) fn check_csrf(sent: &str, expected: &str) -> Result<(), AppError> {
    if !sent.is_empty() && auth::constant_time_eq(sent.as_bytes(), expected.as_bytes()) {
        Ok(())
    } else {
        Err(AppError::Forbidden(
            "missing or wrong CSRF token (reload the form and try again)".to_owned(),
        ))
    }
}

/// `403` if the request has an `Origin` that is not its own `Host`.
pub(crate) fn check_origin(headers: &HeaderMap) -> Result<(), AppError> {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return Ok(());
    };
    let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    let origin_authority = origin.to_str().ok().and_then(|o| {
        o.strip_prefix("http://")
            .or_else(|| o.strip_prefix("https://"))
    });
    match (origin_authority, host) {
        (Some(origin), Some(host)) if origin.eq_ignore_ascii_case(host) => Ok(()),
        _ => Err(AppError::Forbidden(format!(
            "cross-origin post refused (Origin {:?} is not this station)",
            origin.to_str().unwrap_or("?")
        ))),
    }
}

/// The client's IP address, when the server was started with connect info.
pub(crate) struct ClientIp(pub Option<IpAddr>);

impl<S: Send + Sync> FromRequestParts<S> for ClientIp {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Ok(ClientIp(
            parts
                .extensions
                .get::<ConnectInfo<SocketAddr>>()
                .map(|info| info.0.ip()),
        ))
    }
}
