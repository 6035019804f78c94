//! Users, roles, tokens and sessions over a real socket: the protected route
//! `POST /api/devices/{serial}/notes` refuses and accepts the right callers, the audit rows
//! exist, the login form's CSRF, rate limit and cookie attributes hold, anonymous reads can
//! be turned off. The command lines are in `auth_cli.rs`.

use reqwest::StatusCode;
use reqwest::header::{COOKIE, HeaderMap, ORIGIN, RETRY_AFTER, SET_COOKIE, WWW_AUTHENTICATE};
use serde_json::{Value, json};
use strapcal::auth::{self, Role};
use strapcal::config::HttpConfig;
use strapcal::http::AppState;
use strapcal::storage::Store;

use crate::fixtures::device;
use crate::http::Server;

pub(crate) const PASSWORD: &str = "correct horse battery";

/// A client that shows redirects instead of following them.
fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
}

/// A store with device SB-001 and users vera (viewer), otto (operator), erin (engineer),
/// each with [`PASSWORD`].
async fn seeded_store() -> Store {
    let store = Store::open_in_memory().await.unwrap();
    store.upsert_device(&device("SB-001")).await.unwrap();
    add_users(&store).await;
    store
}

/// Users vera (viewer), otto (operator), erin (engineer), each with [`PASSWORD`].
pub(crate) async fn add_users(store: &Store) {
    let phc = auth::hash_password(PASSWORD).unwrap();
    for (name, role) in [
        ("vera", Role::Viewer),
        ("otto", Role::Operator),
        ("erin", Role::Engineer),
    ] {
        store.add_user(name, role, &phc, "cli:test").await.unwrap();
    }
}

async fn station(http: HttpConfig) -> (Server, Store) {
    let store = seeded_store().await;
    let server = Server::start_with(AppState::with_config(store.clone(), http)).await;
    (server, store)
}

/// A new token with `role`, as `strapcal token create` makes it: (id, token).
pub(crate) async fn token(store: &Store, role: Role) -> (i64, String) {
    let secret = auth::new_token_secret().unwrap();
    let id = store
        .create_token(role, "test", &auth::sha256(secret.as_bytes()), "cli:test")
        .await
        .unwrap();
    (id, auth::format_token(id, &secret))
}

/// The `Set-Cookie` header of cookie `name`.
fn set_cookie<'h>(headers: &'h HeaderMap, name: &str) -> Option<&'h str> {
    headers
        .get_all(SET_COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .find(|v| v.starts_with(&format!("{name}=")))
}

/// The value of a `Set-Cookie` header.
fn cookie_value(set_cookie: &str) -> &str {
    let pair = set_cookie.split(';').next().unwrap();
    pair.split_once('=').unwrap().1
}

/// The login form's CSRF token (hidden field) and its cookie, from `GET /login`.
async fn login_form(server: &Server) -> (String, String) {
    let response = client().get(server.url("/login")).send().await.unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    let cookie = set_cookie(response.headers(), "strapcal_login_csrf")
        .map(|c| cookie_value(c).to_owned())
        .expect("GET /login sets the login CSRF cookie");
    let html = response.text().await.unwrap();
    let marker = r#"name="csrf" value=""#;
    let start = html.find(marker).expect("the form has a csrf field") + marker.len();
    let field = html[start..].split('"').next().unwrap().to_owned();
    (field, cookie)
}

/// `POST /login` with `name` and `password` through the form flow.
async fn post_login(server: &Server, name: &str, password: &str) -> reqwest::Response {
    let (field, cookie) = login_form(server).await;
    client()
        .post(server.url("/login"))
        .header(COOKIE, format!("strapcal_login_csrf={cookie}"))
        .form(&[("name", name), ("password", password), ("csrf", &field)])
        .send()
        .await
        .unwrap()
}

/// A logged-in session: the cookie header value and the session's CSRF token.
struct Session {
    cookie: String,
    csrf: String,
}

async fn login(server: &Server, name: &str) -> Session {
    let response = post_login(server, name, PASSWORD).await;
    assert_eq!(response.status(), StatusCode::SEE_OTHER, "login of {name}");
    let set = set_cookie(response.headers(), "strapcal_session").expect("a session cookie");
    let cookie = format!("strapcal_session={}", cookie_value(set));
    let me: Value = client()
        .get(server.url("/api/session"))
        .header(COOKIE, &cookie)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(me["actor"], format!("user:{name}"));
    let csrf = me["csrf_token"].as_str().unwrap().to_owned();
    Session { cookie, csrf }
}

/// `POST /api/devices/SB-001/notes` with `text`, authenticated by `auth` (a header).
pub(crate) async fn post_note(
    server: &Server,
    auth: Option<(&str, String)>,
    text: &str,
) -> (u16, Value) {
    let mut request = client()
        .post(server.url("/api/devices/SB-001/notes"))
        .json(&json!({ "text": text }));
    if let Some((name, value)) = auth {
        request = request.header(name, value);
    }
    let response = request.send().await.unwrap();
    let status = response.status().as_u16();
    (status, response.json().await.unwrap())
}

pub(crate) fn bearer(token: &str) -> Option<(&'static str, String)> {
    Some(("authorization", format!("Bearer {token}")))
}

/// A session's JSON post: the cookie and the CSRF header.
async fn post_note_as(server: &Server, session: &Session, csrf: &str, text: &str) -> (u16, Value) {
    let response = client()
        .post(server.url("/api/devices/SB-001/notes"))
        .header(COOKIE, &session.cookie)
        .header("x-csrf-token", csrf)
        .json(&json!({ "text": text }))
        .send()
        .await
        .unwrap();
    let status = response.status().as_u16();
    (status, response.json().await.unwrap())
}

#[tokio::test]
async fn protected_route_refuses_anonymous_viewer_wrong_and_revoked_tokens() {
    let (server, store) = station(HttpConfig::default()).await;

    let response = client()
        .post(server.url("/api/devices/SB-001/notes"))
        .json(&json!({ "text": "x" }))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED, "anonymous");
    assert_eq!(response.headers()[WWW_AUTHENTICATE], "Bearer");
    let body: Value = response.json().await.unwrap();
    assert!(
        body["error"]
            .as_str()
            .unwrap()
            .contains("not authenticated")
    );

    let vera = login(&server, "vera").await;
    let (status, body) = post_note_as(&server, &vera, &vera.csrf, "x").await;
    assert_eq!(status, 403, "a viewer's session: {body}");
    assert!(
        body["error"]
            .as_str()
            .unwrap()
            .contains("user:vera is a viewer")
    );

    let (_, viewer_token) = token(&store, Role::Viewer).await;
    let (status, body) = post_note(&server, bearer(&viewer_token), "x").await;
    assert_eq!(status, 403, "a viewer's token: {body}");

    let (id, operator_token) = token(&store, Role::Operator).await;
    let last = if operator_token.ends_with('0') {
        "1"
    } else {
        "0"
    };
    let wrong = format!("{}{last}", &operator_token[..operator_token.len() - 1]);
    for bad in [wrong.as_str(), "sct_1_nothex", "nonsense"] {
        let (status, body) = post_note(&server, bearer(bad), "x").await;
        assert_eq!(status, 401, "token {bad}: {body}");
        assert_eq!(body["error"], "invalid or revoked API token");
    }
    let (status, _) = post_note(&server, Some(("authorization", "Basic abc".into())), "x").await;
    assert_eq!(status, 401, "not a bearer token");

    let (status, _) = post_note(&server, bearer(&operator_token), "before revoking").await;
    assert_eq!(status, 201);
    store.revoke_token(id, "cli:test").await.unwrap();
    let (status, body) = post_note(&server, bearer(&operator_token), "after revoking").await;
    assert_eq!(status, 401, "a revoked token: {body}");
    // A wrong token is refused on read routes too, not taken as anonymous.
    let response = client()
        .get(server.url("/api/devices"))
        .header("authorization", format!("Bearer {operator_token}"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(
        store
            .device_notes(&crate::fixtures::serial("SB-001"))
            .await
            .unwrap()
            .len(),
        1
    );
}

#[tokio::test]
async fn operator_token_and_session_are_accepted_and_audited() {
    let (server, store) = station(HttpConfig::default()).await;
    let (token_id, operator_token) = token(&store, Role::Operator).await;
    let (status, note) = post_note(&server, bearer(&operator_token), "fixture swapped").await;
    assert_eq!(status, 201, "{note}");
    assert_eq!(note["author"], format!("token:{token_id}"));

    let otto = login(&server, "otto").await;
    let (status, note) = post_note_as(&server, &otto, &otto.csrf, "gyro Z noisy").await;
    assert_eq!(status, 201, "{note}");
    assert_eq!(note["author"], "user:otto");

    let (status, notes) = server.get_json("/api/devices/SB-001/notes").await;
    assert_eq!(status, 200);
    let texts: Vec<&str> = notes
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["text"].as_str().unwrap())
        .collect();
    assert_eq!(texts, ["fixture swapped", "gyro Z noisy"]);

    let (_, engineer_token) = token(&store, Role::Engineer).await;
    let audit = |query: String, token: &str| {
        let request = client()
            .get(server.url(&format!("/api/audit{query}")))
            .header("authorization", format!("Bearer {token}"));
        async move {
            let response = request.send().await.unwrap();
            (
                response.status().as_u16(),
                response.json::<Value>().await.unwrap(),
            )
        }
    };
    let (status, _) = audit(String::new(), &operator_token).await;
    assert_eq!(status, 403, "the audit log needs an engineer");
    let (status, page) = audit("?limit=1000".into(), &engineer_token).await;
    assert_eq!(status, 200, "{page}");
    let entries = page["entries"].as_array().unwrap();
    let row = |actor: &str, action: &str| {
        entries
            .iter()
            .find(|e| e["actor"] == actor && e["action"] == action)
            .unwrap_or_else(|| panic!("no audit row {actor} {action}: {page}"))
    };
    let by_token = row(&format!("token:{token_id}"), "device.note");
    assert_eq!(by_token["target"], "device:SB-001");
    assert!(by_token["at"].as_str().unwrap().starts_with("20"));
    assert_eq!(by_token["detail"]["note_id"], 1);
    assert_eq!(row("user:otto", "device.note")["detail"]["note_id"], 2);
    assert_eq!(row("user:otto", "login")["target"], "user:otto");
    row("cli:test", "user.add");
    row("cli:test", "token.create");
    assert_eq!(page["next_after"], Value::Null);

    // Keyset pages: two rows at a time, no row twice, none missed.
    let mut seen = Vec::new();
    let mut after = 0;
    loop {
        let (status, page) = audit(format!("?limit=2&after={after}"), &engineer_token).await;
        assert_eq!(status, 200);
        seen.extend(
            page["entries"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e["id"].clone()),
        );
        match page["next_after"].as_i64() {
            Some(next) => after = next,
            None => break,
        }
    }
    let all: Vec<Value> = entries.iter().map(|e| e["id"].clone()).collect();
    assert_eq!(seen, all);
    let (status, _) = audit("?limit=0".into(), &engineer_token).await;
    assert_eq!(status, 400);
}

#[tokio::test]
async fn csrf_missing_or_wrong_and_foreign_origins_are_403() {
    let (server, _store) = station(HttpConfig::default()).await;
    let otto = login(&server, "otto").await;
    let (status, body) = post_note_as(&server, &otto, "", "x").await;
    assert_eq!(status, 403, "no CSRF header: {body}");
    let wrong = "0".repeat(otto.csrf.len());
    let (status, body) = post_note_as(&server, &otto, &wrong, "x").await;
    assert_eq!(status, 403, "wrong CSRF header: {body}");
    assert!(body["error"].as_str().unwrap().contains("CSRF"));

    let (field, cookie) = login_form(&server).await;
    let form = |csrf: &str| {
        [
            ("name", "otto".to_owned()),
            ("password", PASSWORD.to_owned()),
            ("csrf", csrf.to_owned()),
        ]
    };
    let post = || client().post(server.url("/login"));
    let status = |r: reqwest::Response| r.status();
    let no_cookie = post().form(&form(&field)).send().await.unwrap();
    assert_eq!(status(no_cookie), StatusCode::FORBIDDEN, "no login cookie");
    let login_cookie = format!("strapcal_login_csrf={cookie}");
    let wrong_field = post()
        .header(COOKIE, &login_cookie)
        .form(&form(&wrong))
        .send()
        .await
        .unwrap();
    assert_eq!(
        status(wrong_field),
        StatusCode::FORBIDDEN,
        "wrong form token"
    );
    let foreign = post()
        .header(COOKIE, &login_cookie)
        .header(ORIGIN, "http://evil.example")
        .form(&form(&field))
        .send()
        .await
        .unwrap();
    assert_eq!(status(foreign), StatusCode::FORBIDDEN, "foreign Origin");
    let own_origin = server.url("");
    let same = post()
        .header(COOKIE, &login_cookie)
        .header(ORIGIN, own_origin)
        .form(&form(&field))
        .send()
        .await
        .unwrap();
    assert_eq!(
        status(same),
        StatusCode::SEE_OTHER,
        "own Origin, right token"
    );

    // Logout needs the session's token too, then ends the session.
    let logout = |csrf: String| {
        client()
            .post(server.url("/logout"))
            .header(COOKIE, &otto.cookie)
            .form(&[("csrf", csrf)])
            .send()
    };
    assert_eq!(
        logout(wrong.clone()).await.unwrap().status(),
        StatusCode::FORBIDDEN
    );
    let done = logout(otto.csrf.clone()).await.unwrap();
    assert_eq!(done.status(), StatusCode::SEE_OTHER);
    assert!(
        set_cookie(done.headers(), "strapcal_session")
            .unwrap()
            .contains("Max-Age=0")
    );
    let (status, _) = post_note_as(&server, &otto, &otto.csrf, "after logout").await;
    assert_eq!(status, 401, "the session is gone server-side");
}

#[tokio::test]
async fn login_rate_limit_trips_and_refuses_even_the_right_password() {
    let (server, _store) = station(HttpConfig::default()).await;
    for attempt in 1..=5 {
        let response = post_login(&server, "otto", "wrong password!").await;
        assert_eq!(
            response.status(),
            StatusCode::UNAUTHORIZED,
            "attempt {attempt}"
        );
        let html = response.text().await.unwrap();
        assert!(html.contains("wrong user name or password"), "{html}");
    }
    for (name, why) in [
        ("otto", "the name is limited"),
        ("erin", "the address is limited"),
    ] {
        let response = post_login(&server, name, PASSWORD).await;
        assert_eq!(response.status(), StatusCode::TOO_MANY_REQUESTS, "{why}");
        let retry_s: u64 = response.headers()[RETRY_AFTER]
            .to_str()
            .unwrap()
            .parse()
            .unwrap();
        assert!((1..=300).contains(&retry_s), "Retry-After {retry_s}");
        let body: Value = response.json().await.unwrap();
        assert!(
            body["error"]
                .as_str()
                .unwrap()
                .contains("too many failed logins")
        );
    }
}

#[tokio::test]
async fn an_unknown_user_is_refused_like_a_wrong_password() {
    let (server, _store) = station(HttpConfig::default()).await;
    let response = post_login(&server, "nobody", PASSWORD).await;
    assert_eq!(response.status(), StatusCode::UNAUTHORIZED);
    assert!(set_cookie(response.headers(), "strapcal_session").is_none());
}

#[tokio::test]
async fn cookies_are_http_only_strict_and_secure_only_behind_tls() {
    for behind_tls in [false, true] {
        let http = HttpConfig {
            behind_tls,
            ..HttpConfig::default()
        };
        let (server, _store) = station(http).await;
        let response = post_login(&server, "otto", PASSWORD).await;
        assert_eq!(response.status(), StatusCode::SEE_OTHER);
        assert_eq!(response.headers()["location"], "/");
        let session = set_cookie(response.headers(), "strapcal_session").unwrap();
        let attributes: Vec<&str> = session.split("; ").skip(1).collect();
        for wanted in ["HttpOnly", "SameSite=Strict", "Path=/", "Max-Age=43200"] {
            assert!(attributes.contains(&wanted), "{wanted} in {session}");
        }
        assert_eq!(attributes.contains(&"Secure"), behind_tls, "{session}");
        assert_eq!(cookie_value(session).len(), 64, "32 random bytes in hex");
        let form = client().get(server.url("/login")).send().await.unwrap();
        let login_cookie = set_cookie(form.headers(), "strapcal_login_csrf").unwrap();
        assert!(login_cookie.contains("HttpOnly") && login_cookie.contains("SameSite=Strict"));
        assert_eq!(
            login_cookie.contains("Secure"),
            behind_tls,
            "{login_cookie}"
        );
    }
}

#[tokio::test]
async fn anonymous_read_is_refused_when_configured_off() {
    let (open, _store) = station(HttpConfig::default()).await;
    assert_eq!(
        open.get("/api/devices").await.0,
        200,
        "loopback default: open"
    );
    assert_eq!(open.get("/api/devices/SB-001/notes").await.0, 200);

    let http = HttpConfig {
        anonymous_read: Some(false),
        ..HttpConfig::default()
    };
    let (server, store) = station(http).await;
    for path in [
        "/api/devices",
        "/api/devices/SB-001/runs",
        "/api/devices/SB-001/notes",
    ] {
        let (status, body) = server.get_json(path).await;
        assert_eq!(status, 401, "anonymous {path}: {body}");
        assert!(
            body["error"]
                .as_str()
                .unwrap()
                .contains("not authenticated")
        );
    }
    let page = client().get(server.url("/")).send().await.unwrap();
    assert_eq!(page.status(), StatusCode::SEE_OTHER);
    assert_eq!(page.headers()["location"], "/login");
    assert_eq!(
        server.get("/login").await.0,
        200,
        "the login page stays open"
    );
    assert_eq!(server.get("/static/style.css").await.0, 200);

    let (_, viewer_token) = token(&store, Role::Viewer).await;
    let response = client()
        .get(server.url("/api/devices"))
        .header("authorization", format!("Bearer {viewer_token}"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK, "a viewer reads");
    let vera = login(&server, "vera").await;
    let response = client()
        .get(server.url("/api/devices/SB-001/notes"))
        .header(COOKIE, &vera.cookie)
        .send()
        .await
        .unwrap();
    assert_eq!(
        response.status(),
        StatusCode::OK,
        "a viewer's session reads"
    );

    // Unset, the default follows the listen address.
    let state = AppState::new(store.clone());
    assert!(state.anonymous_read());
    let state = state.listening_on("0.0.0.0:8080".parse().unwrap());
    assert!(!state.anonymous_read());
}

#[tokio::test]
async fn notes_are_validated() {
    let (server, store) = station(HttpConfig::default()).await;
    let (_, operator_token) = token(&store, Role::Operator).await;
    for text in ["", "   ", &"x".repeat(4097)] {
        let (status, body) = post_note(&server, bearer(&operator_token), text).await;
        assert_eq!(status, 400, "{} bytes: {body}", text.len());
    }
    let (status, _) = post_note(&server, bearer(&operator_token), &"x".repeat(4096)).await;
    assert_eq!(status, 201, "4 KiB is allowed");
    let bad_json = client()
        .post(server.url("/api/devices/SB-001/notes"))
        .header("authorization", format!("Bearer {operator_token}"))
        .header("content-type", "application/json")
        .body("{\"text\": ")
        .send()
        .await
        .unwrap();
    assert_eq!(bad_json.status(), StatusCode::BAD_REQUEST);
    let body: Value = bad_json.json().await.unwrap();
    assert!(body["error"].as_str().unwrap().starts_with("invalid note"));
    let unknown = client()
        .post(server.url("/api/devices/NOBODY/notes"))
        .header("authorization", format!("Bearer {operator_token}"))
        .json(&json!({ "text": "x" }))
        .send()
        .await
        .unwrap();
    assert_eq!(unknown.status(), StatusCode::NOT_FOUND);
    assert_eq!(server.get("/api/devices/NOBODY/notes").await.0, 404);
}
