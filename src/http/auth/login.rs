//! `GET /login`, `POST /login` and `POST /logout`: the login form, the session cookie and
//! its end.
//!
//! The login form is protected by a double-submit token (the `strapcal_login_csrf` cookie
//! and the form's hidden `csrf` field must match: a page elsewhere can post the form but not
//! read or set the cookie), the logout form by the session's own synchronizer token, and
//! both by the `Origin` check. Failed logins are rate-limited ([`super::limit`]) before any
//! password is hashed; argon2 runs in `spawn_blocking`, and an unknown name is checked
//! against a dummy hash so that it costs as long as a known one.

use std::time::Duration;

use axum::Form;
use axum::extract::State;
use axum::extract::rejection::FormRejection;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{Html, IntoResponse, Redirect, Response};
use serde::Deserialize;

use super::limit::LimitKey;
use super::{Caller, ClientIp, SESSION_COOKIE, check_csrf, check_origin, cookie};
use crate::auth;
use crate::http::{AppError, AppState};

/// The cookie of the login form's double-submit CSRF token.
pub const LOGIN_CSRF_COOKIE: &str = "strapcal_login_csrf";

/// How long a session lasts, cookie and server side alike.
pub const SESSION_TTL: Duration = Duration::from_secs(12 * 3600);

/// How long a login form may be left open before it is posted.
const LOGIN_FORM_TTL: Duration = Duration::from_secs(3600);

/// A `Set-Cookie` value: HttpOnly, SameSite=Strict, `Secure` when `secure`.
fn set_cookie(name: &str, value: &str, path: &str, max_age: Duration, secure: bool) -> HeaderValue {
    let secure = if secure { "; Secure" } else { "" };
    let text = format!(
        "{name}={value}; Path={path}; Max-Age={}; HttpOnly; SameSite=Strict{secure}",
        max_age.as_secs()
    );
    HeaderValue::try_from(text).expect("cookie names and hex values are valid header text")
}

/// The login page with a fresh double-submit token (in the form and in its cookie).
fn render_login(
    state: &AppState,
    status: StatusCode,
    error: Option<&str>,
    name: &str,
) -> Result<Response, AppError> {
    let csrf = auth::new_csrf_token()?;
    let html = state.templates.render(
        "login.html",
        serde_json::json!({ "csrf": &csrf, "error": error, "name": name }),
    )?;
    let cookie = set_cookie(
        LOGIN_CSRF_COOKIE,
        &csrf,
        "/login",
        LOGIN_FORM_TTL,
        state.http.behind_tls,
    );
    Ok((status, [(header::SET_COOKIE, cookie)], Html(html)).into_response())
}

/// `GET /login`
pub(super) async fn login_page(State(state): State<AppState>) -> Result<Response, AppError> {
    render_login(&state, StatusCode::OK, None, "")
}

/// The login form's fields.
#[derive(Debug, Deserialize)]
pub(super) struct LoginForm {
    name: String,
    password: String,
    #[serde(default)]
    csrf: String,
}

/// `POST /login`: `303` to `/` with the session cookie, `401` with the form again, `403` on a
/// CSRF or `Origin` failure, `429` + `Retry-After` while the name or the address is limited.
pub(super) async fn login(
    State(state): State<AppState>,
    ClientIp(ip): ClientIp,
    headers: HeaderMap,
    form: Result<Form<LoginForm>, FormRejection>,
) -> Result<Response, AppError> {
    check_origin(&headers)?;
    let Form(form) = form.map_err(|e| AppError::BadRequest(format!("invalid login form: {e}")))?;
    check_csrf(
        &form.csrf,
        cookie(&headers, LOGIN_CSRF_COOKIE).unwrap_or(""),
    )?;
    let name = form.name.trim().to_ascii_lowercase();
    let mut keys = vec![LimitKey::Name(name.clone())];
    keys.extend(ip.map(LimitKey::Ip));
    if let Err(wait) = state.auth.limiter.check(&keys) {
        let retry_after_s = wait.as_secs() + u64::from(wait.subsec_nanos() > 0);
        tracing::warn!(user = %name, ?ip, "login refused: too many failed attempts");
        return Err(AppError::TooManyRequests {
            message: format!("too many failed logins; try again in {retry_after_s} s"),
            retry_after_s,
        });
    }
    let plausible =
        auth::check_user_name(&name).is_ok() && form.password.len() <= auth::MAX_PASSWORD_BYTES;
    let user = if plausible {
        state.store.find_user(&name).await?
    } else {
        None
    };
    let password = form.password;
    let stored = user.as_ref().map(|u| u.password_hash.clone());
    let verified = tokio::task::spawn_blocking(move || match stored {
        Some(phc) => auth::verify_password(&password, &phc),
        None if plausible => Ok(auth::verify_against_dummy(&password)),
        None => Ok(false),
    })
    .await
    .map_err(|e| AppError::Auth(auth::AuthError::Hash(format!("verification task: {e}"))))??;
    let user = match user {
        Some(user) if verified => user,
        _ => {
            state.auth.limiter.record_failure(&keys);
            tracing::warn!(user = %name, ?ip, "failed login");
            return render_login(
                &state,
                StatusCode::UNAUTHORIZED,
                Some("wrong user name or password"),
                &name,
            );
        }
    };
    state.auth.limiter.reset(&keys);
    state.store.expire_sessions().await?;
    let session_id = auth::new_session_id()?;
    let csrf = auth::new_csrf_token()?;
    let expires_at = chrono::Utc::now()
        + chrono::Duration::from_std(SESSION_TTL).expect("12 h fits a chrono duration");
    let detail = serde_json::json!({ "ip": ip.map(|ip| ip.to_string()) });
    state
        .store
        .create_session(
            &auth::sha256(session_id.as_bytes()),
            &user.name,
            &csrf,
            expires_at,
            detail,
        )
        .await?;
    let secure = state.http.behind_tls;
    let mut response = Redirect::to("/").into_response();
    let set = response.headers_mut();
    set.append(
        header::SET_COOKIE,
        set_cookie(SESSION_COOKIE, &session_id, "/", SESSION_TTL, secure),
    );
    set.append(
        header::SET_COOKIE,
        set_cookie(LOGIN_CSRF_COOKIE, "", "/login", Duration::ZERO, secure),
    );
    Ok(response)
}

/// The logout form's fields.
#[derive(Debug, Deserialize)]
pub(super) struct LogoutForm {
    #[serde(default)]
    csrf: String,
}

/// `POST /logout` (form field `csrf`: the session's token): ends the session, clears the
/// cookie, `303` to `/login`.
pub(super) async fn logout(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    form: Result<Form<LogoutForm>, FormRejection>,
) -> Result<Response, AppError> {
    check_origin(&headers)?;
    let Caller::Session(session) = &caller else {
        return Ok(Redirect::to("/login").into_response());
    };
    let Form(form) = form.map_err(|e| AppError::BadRequest(format!("invalid logout form: {e}")))?;
    check_csrf(&form.csrf, &session.csrf_token)?;
    let actor = format!("user:{}", session.user);
    state.store.delete_session(&session.id_hash, &actor).await?;
    let mut response = Redirect::to("/login").into_response();
    response.headers_mut().append(
        header::SET_COOKIE,
        set_cookie(
            SESSION_COOKIE,
            "",
            "/",
            Duration::ZERO,
            state.http.behind_tls,
        ),
    );
    Ok(response)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_login_template_renders_and_escapes() {
        let html = crate::http::Templates::load()
            .unwrap()
            .render(
                "login.html",
                serde_json::json!({ "csrf": "abc", "error": "<b>bad</b>", "name": "\"x" }),
            )
            .unwrap();
        assert!(html.contains(r#"name="csrf" value="abc""#), "{html}");
        assert!(html.contains("&lt;b&gt;bad"), "{html}");
        assert!(!html.contains("<b>"), "{html}");
        assert!(html.contains(r#"value="&quot;x""#), "{html}");
    }

    #[test]
    fn cookies_carry_their_attributes() {
        let plain = set_cookie("a", "b", "/", SESSION_TTL, false);
        assert_eq!(
            plain.to_str().unwrap(),
            "a=b; Path=/; Max-Age=43200; HttpOnly; SameSite=Strict"
        );
        let secure = set_cookie("a", "b", "/", SESSION_TTL, true);
        assert!(secure.to_str().unwrap().ends_with("; Secure"));
    }
}
