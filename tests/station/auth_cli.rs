//! `strapcal user`, `strapcal token` and `strapcal serve`'s refusal of an open station, as a
//! person runs them: a temp-dir database, the real binary, then the server over what they
//! stored.

use strapcal::auth::{self, Role};
use strapcal::storage::Store;

use crate::auth::{PASSWORD, bearer, post_note};
use crate::cli::strapcal;
use crate::fixtures::device;
use crate::http::Server;

fn run(args: &[&str], db: &std::path::Path, stdin: &str) -> std::process::Output {
    use std::io::Write as _;
    let mut child = strapcal()
        .args(args)
        .arg("--db")
        .arg(db)
        .env("USER", "tester")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[tokio::test]
async fn cli_users_tokens_and_the_non_loopback_refusal() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");

    let serve = run(&["serve", "--listen", "0.0.0.0:0"], &db, "");
    let stderr = text(&serve.stderr);
    assert!(
        !serve.status.success(),
        "an open station must not start: {stderr}"
    );
    assert!(stderr.contains("strapcal user add"), "way 1: {stderr}");
    assert!(
        stderr.contains("loopback") && stderr.contains("proxy"),
        "way 2: {stderr}"
    );

    let short = run(
        &[
            "user",
            "add",
            "alice",
            "--role",
            "operator",
            "--password-stdin",
        ],
        &db,
        "short\n",
    );
    assert!(!short.status.success());
    assert!(
        text(&short.stderr).contains("at least 12"),
        "{}",
        text(&short.stderr)
    );
    let empty = run(
        &[
            "user",
            "add",
            "alice",
            "--role",
            "operator",
            "--password-stdin",
        ],
        &db,
        "\n",
    );
    assert!(
        text(&empty.stderr).contains("empty"),
        "{}",
        text(&empty.stderr)
    );
    let added = run(
        &[
            "user",
            "add",
            "alice",
            "--role",
            "operator",
            "--password-stdin",
        ],
        &db,
        &format!("{PASSWORD}\n"),
    );
    assert!(added.status.success(), "{}", text(&added.stderr));
    let again = run(
        &[
            "user",
            "add",
            "alice",
            "--role",
            "viewer",
            "--password-stdin",
        ],
        &db,
        &format!("{PASSWORD}\n"),
    );
    assert!(
        text(&again.stderr).contains("already exists"),
        "{}",
        text(&again.stderr)
    );
    let bob = run(&["user", "remove", "bob"], &db, "");
    assert!(!bob.status.success());
    assert!(text(&bob.stderr).contains(&format!("no user named bob in {}", db.display())));
    let bad_role = run(
        &["user", "add", "carl", "--role", "admin", "--password-stdin"],
        &db,
        "",
    );
    assert!(!bad_role.status.success());

    let created = run(
        &["token", "create", "--role", "operator", "--label", "line-3"],
        &db,
        "",
    );
    assert!(created.status.success(), "{}", text(&created.stderr));
    let token = text(&created.stdout).trim().to_owned();
    assert!(token.starts_with("sct_1_") && token.len() == 70, "{token}");
    assert!(text(&created.stderr).contains("will not be shown again"));
    let listed = run(&["token", "list"], &db, "");
    assert!(text(&listed.stdout).contains("line-3"));
    assert!(
        !text(&listed.stdout).contains(&token[6..]),
        "the secret is never listed"
    );
    let users = run(&["user", "list"], &db, "");
    assert!(text(&users.stdout).contains("alice") && text(&users.stdout).contains("operator"));

    // The token and the password the command line stored work at the server.
    let store = Store::open(&db).await.unwrap();
    store.upsert_device(&device("SB-001")).await.unwrap();
    let user = store.find_user("alice").await.unwrap().unwrap();
    assert_eq!(user.role, Role::Operator);
    assert!(auth::verify_password(PASSWORD, &user.password_hash).unwrap());
    let server = Server::start(store.clone()).await;
    let (status, body) = post_note(&server, bearer(&token), "via the CLI's token").await;
    assert_eq!(status, 201, "{body}");

    let revoked = run(&["token", "revoke", "1"], &db, "");
    assert!(revoked.status.success(), "{}", text(&revoked.stderr));
    let (status, _) = post_note(&server, bearer(&token), "after revoking").await;
    assert_eq!(status, 401);
    let twice = run(&["token", "revoke", "1"], &db, "");
    assert!(text(&twice.stderr).contains("already revoked"));
    let passwd = run(
        &["user", "passwd", "alice", "--password-stdin"],
        &db,
        "another long password\n",
    );
    assert!(passwd.status.success(), "{}", text(&passwd.stderr));
    let removed = run(&["user", "remove", "alice"], &db, "");
    assert!(removed.status.success(), "{}", text(&removed.stderr));

    let actions: Vec<(String, String, String)> = store
        .audit(0, 100)
        .await
        .unwrap()
        .into_iter()
        .map(|e| (e.actor, e.action, e.target))
        .collect();
    let cli = |action: &str, target: &str| {
        (
            "cli:tester".to_owned(),
            action.to_owned(),
            target.to_owned(),
        )
    };
    for wanted in [
        cli("user.add", "user:alice"),
        cli("token.create", "token:1"),
        cli("token.revoke", "token:1"),
        cli("user.passwd", "user:alice"),
        cli("user.remove", "user:alice"),
        (
            "token:1".to_owned(),
            "device.note".to_owned(),
            "device:SB-001".to_owned(),
        ),
    ] {
        assert!(actions.contains(&wanted), "{wanted:?} in {actions:?}");
    }
}
