//! Request guards and response headers every route gets:
//! - [`host_guard`]: `Host` and `Origin` must name an allowed host (`[http] allowed_hosts`,
//!   loopback names by default), so that a DNS-rebinding page, which reaches the station
//!   under its own host name, is refused;
//! - [`etag`]: a weak `ETag` on every successful read and `304 Not Modified` for a matching
//!   `If-None-Match`, with `Cache-Control: no-cache` (revalidate every time: the data changes
//!   as runs land) unless the handler set its own; a streamed body passes without one;
//! - [`security_headers`]: CSP without inline script, `nosniff`, no framing, no referrer
//!   to other sites;
//! - [`overloaded`]: the answer of the load shedder and the request timeout, `503` +
//!   `Retry-After`.

use std::hash::{DefaultHasher, Hash, Hasher};

use axum::BoxError;
use axum::body::{Body, HttpBody as _};
use axum::extract::{Request, State};
use axum::http::{HeaderName, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use tower_http::set_header::SetResponseHeaderLayer;

use super::{AppError, AppState};

/// Largest response body [`etag`] hashes; a larger one is passed on without an `ETag`.
const MAX_ETAG_BODY: usize = 32 << 20;

/// Refuses a request whose `Host` (or absolute URI authority) or `Origin` names a host that
/// is not allowed, with 403 and the JSON error naming it.
pub(super) async fn host_guard(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    // Both the Host header and an absolute-form request target's authority must be allowed.
    let host = request
        .headers()
        .get(header::HOST)
        .map(|h| h.to_str().unwrap_or(""));
    let authority = request.uri().authority().map(|a| a.as_str());
    if host.is_none() && authority.is_none() {
        return AppError::BadRequest("the request has no Host header".into()).into_response();
    }
    for named in [host, authority].into_iter().flatten() {
        if !state.allows_host(host_name(named)) {
            return AppError::Forbidden(format!(
                "host {named:?} is not served here (allowed: {}; see [http] allowed_hosts)",
                state.allowed_hosts.join(", ")
            ))
            .into_response();
        }
    }
    if let Some(origin) = request.headers().get(header::ORIGIN) {
        let origin = origin.to_str().unwrap_or("");
        let allowed = origin
            .split_once("://")
            .filter(|(scheme, _)| matches!(*scheme, "http" | "https"))
            .is_some_and(|(_, authority)| state.allows_host(host_name(authority)));
        if !allowed {
            return AppError::Forbidden(format!(
                "requests from origin {origin:?} are refused (allowed hosts: {}; see [http] allowed_hosts)",
                state.allowed_hosts.join(", ")
            ))
            .into_response();
        }
    }
    next.run(request).await
}

/// The host name of a `Host` value or URI authority: without port and userinfo, lower case,
/// without a trailing dot; an IPv6 literal keeps its brackets.
pub(super) fn host_name(authority: &str) -> String {
    let authority = authority.rsplit('@').next().unwrap_or(authority);
    let name = if let Some(rest) = authority.strip_prefix('[') {
        match rest.find(']') {
            Some(end) => &authority[..end + 2],
            None => authority,
        }
    } else {
        authority.split(':').next().unwrap_or(authority)
    };
    name.trim_end_matches('.').to_ascii_lowercase()
}

/// Adds a weak `ETag` to a successful `GET`/`HEAD` answer and turns it into `304` when the
/// client's `If-None-Match` matches.
pub(super) async fn etag(request: Request, next: Next) -> Response {
    let is_read = matches!(*request.method(), Method::GET | Method::HEAD);
    let if_none_match = request.headers().get(header::IF_NONE_MATCH).cloned();
    let response = next.run(request).await;
    if !is_read || response.status() != StatusCode::OK {
        return response;
    }
    // A streamed body (its size unknown until it is sent, e.g. a run's samples CSV) is passed
    // on as it comes, without an ETag.
    if response.body().size_hint().exact().is_none() {
        return response;
    }
    let (mut parts, body) = response.into_parts();
    let bytes = match axum::body::to_bytes(body, MAX_ETAG_BODY).await {
        Ok(bytes) => bytes,
        Err(e) => {
            tracing::warn!(error = %e, "response body not hashed for an ETag");
            return AppError::Unavailable("the response could not be completed".into())
                .into_response();
        }
    };
    let mut hasher = DefaultHasher::new();
    bytes.hash(&mut hasher);
    let tag = format!("W/\"{:016x}\"", hasher.finish());
    let value = HeaderValue::from_str(&tag).expect("hex is a valid header value");
    parts
        .headers
        .entry(header::CACHE_CONTROL)
        .or_insert(HeaderValue::from_static("no-cache"));
    parts.headers.insert(header::ETAG, value.clone());
    if if_none_match.is_some_and(|v| matches_etag(&v, &tag)) {
        parts.status = StatusCode::NOT_MODIFIED;
        parts.headers.remove(header::CONTENT_LENGTH);
        parts.headers.remove(header::CONTENT_TYPE);
        return Response::from_parts(parts, Body::empty());
    }
    Response::from_parts(parts, Body::from(bytes))
}

/// Weak comparison of `If-None-Match` (a list, or `*`) with `tag`.
fn matches_etag(if_none_match: &HeaderValue, tag: &str) -> bool {
    let bare = |t: &str| t.trim().trim_start_matches("W/").to_owned();
    let Ok(list) = if_none_match.to_str() else {
        return false;
    };
    list.trim() == "*" || list.split(',').any(|t| bare(t) == bare(tag))
}

/// The content security policy: nothing but this origin's style sheet, images, script
/// files (the panel's, `/static/panel.js`) and requests back to it; no inline script, no
/// framing, forms only to this origin.
const CSP: &str = "default-src 'none'; script-src 'self'; connect-src 'self'; style-src 'self'; \
                   img-src 'self'; form-action 'self'; frame-ancestors 'none'; base-uri 'none'";

/// The security headers, each added when the handler did not set it.
pub(super) fn security_headers() -> [SetResponseHeaderLayer<HeaderValue>; 5] {
    let header = |name: HeaderName, value: &'static str| {
        SetResponseHeaderLayer::if_not_present(name, HeaderValue::from_static(value))
    };
    [
        header(header::CONTENT_SECURITY_POLICY, CSP),
        header(header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        header(header::X_FRAME_OPTIONS, "DENY"),
        // `same-origin`, not `no-referrer`: under `no-referrer` Chromium sends `Origin: null`
        // with the station's own form posts, and the Origin check refuses them.
        header(header::REFERRER_POLICY, "same-origin"),
        header(
            HeaderName::from_static("cross-origin-resource-policy"),
            "same-origin",
        ),
    ]
}

/// The answer when the load shedder refuses a request or a request runs out of time.
pub(super) async fn overloaded(error: BoxError) -> AppError {
    if error.is::<tower::load_shed::error::Overloaded>() {
        AppError::Unavailable(
            "the station is busy (too many requests in flight); retry shortly".into(),
        )
    } else if error.is::<tower::timeout::error::Elapsed>() {
        AppError::Unavailable("the request took too long and was stopped; retry shortly".into())
    } else {
        tracing::error!(%error, "request failed in a layer");
        AppError::Unavailable("the request could not be completed; retry shortly".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_names_lose_port_userinfo_case_and_trailing_dot() {
        assert_eq!(host_name("LocalHost:8080"), "localhost");
        assert_eq!(host_name("127.0.0.1"), "127.0.0.1");
        assert_eq!(host_name("[::1]:80"), "[::1]");
        assert_eq!(host_name("user@evil.example.:1"), "evil.example");
    }

    #[test]
    fn if_none_match_compares_weakly_and_in_lists() {
        let tag = "W/\"00ff\"";
        for (header, expected) in [
            ("W/\"00ff\"", true),
            ("\"00ff\"", true),
            ("\"aa\", W/\"00ff\"", true),
            ("*", true),
            ("\"00fe\"", false),
        ] {
            let value = HeaderValue::from_static(header);
            assert_eq!(matches_etag(&value, tag), expected, "{header}");
        }
    }
}
