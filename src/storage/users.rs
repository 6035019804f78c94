//! Users, API tokens, login sessions, device notes and the audit log.
//!
//! Every mutation here writes its audit row (who, when, what) in the same `BEGIN IMMEDIATE`
//! transaction as the change itself: a change without its audit row cannot be committed, nor
//! the other way round. Secrets arrive already hashed (see [`crate::auth`]); this module never
//! sees a password or a token.

use serde::Serialize;
use sqlx::{Sqlite, Transaction};
use strapcal_drivers::SerialNumber;

use super::{StorageError, Store, now_text, timestamp_text};
use crate::auth::Role;

/// A user as stored (with the password's PHC string; never sent to a client).
#[derive(Debug, Clone, PartialEq)]
pub struct UserRecord {
    /// Login name.
    pub name: String,
    /// What the user may do.
    pub role: Role,
    /// argon2id PHC string.
    pub password_hash: String,
}

/// A user as listed.
#[derive(Debug, Clone, PartialEq, Serialize, sqlx::FromRow)]
pub struct UserView {
    /// Login name.
    pub name: String,
    /// `viewer`, `operator` or `engineer`.
    pub role: String,
    /// When the user was added (RFC 3339 UTC).
    pub created_at: String,
    /// When the user's role or password last changed.
    pub updated_at: String,
}

/// An API token as listed (never its secret, nor the secret's hash).
#[derive(Debug, Clone, PartialEq, Serialize, sqlx::FromRow)]
pub struct TokenView {
    /// Row id, also the number in the token (`sct_<id>_…`) and in the actor `token:<id>`.
    pub id: i64,
    /// `viewer`, `operator` or `engineer`.
    pub role: String,
    /// What the token is for, as given at creation.
    pub label: String,
    /// The actor that created it.
    pub created_by: String,
    /// When it was created.
    pub created_at: String,
    /// When it was revoked, if it was.
    pub revoked_at: Option<String>,
}

/// What [`Store::revoke_token`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RevokeOutcome {
    /// The token is revoked now.
    Revoked,
    /// No token has that id.
    Unknown,
    /// The token was already revoked, at that time.
    AlreadyRevoked(String),
}

/// A live (unexpired) session, with its user's current role.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRecord {
    /// The logged-in user.
    pub user_name: String,
    /// The user's role now (a changed role applies to open sessions at once).
    pub role: Role,
    /// The session's synchronizer CSRF token.
    pub csrf_token: String,
    /// When the session ends (RFC 3339 UTC).
    pub expires_at: String,
}

/// One audit row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AuditEntry {
    /// Row id, increasing: the key of `GET /api/audit?after=`.
    pub id: i64,
    /// When (RFC 3339 UTC, microseconds).
    pub at: String,
    /// Who: `user:alice`, `token:3` or `cli:<os user>`.
    pub actor: String,
    /// What was done, e.g. `user.add`.
    pub action: String,
    /// What it was done to, e.g. `user:bob`.
    pub target: String,
    /// Details (JSON object).
    pub detail: serde_json::Value,
}

/// A note on a device.
#[derive(Debug, Clone, PartialEq, Serialize, sqlx::FromRow)]
pub struct DeviceNote {
    /// Row id.
    pub id: i64,
    /// The device.
    pub serial: String,
    /// The actor that wrote it.
    pub author: String,
    /// The note (1 byte to 4 KiB of UTF-8).
    pub text: String,
    /// When it was written.
    pub created_at: String,
}

/// Longest device note, bytes.
pub const MAX_NOTE_BYTES: usize = 4096;

/// An audit row to append: `actor` did `action` to `target`.
#[derive(Debug, Clone)]
pub struct NewAudit<'a> {
    /// Who.
    pub actor: &'a str,
    /// What.
    pub action: &'a str,
    /// To what.
    pub target: String,
    /// Details (a JSON object; `{}` for none).
    pub detail: serde_json::Value,
}

impl<'a> NewAudit<'a> {
    /// `actor` did `action` to `target`, without details.
    pub fn new(actor: &'a str, action: &'a str, target: impl Into<String>) -> Self {
        Self {
            actor,
            action,
            target: target.into(),
            detail: serde_json::json!({}),
        }
    }

    /// The same with `detail`.
    pub fn with_detail(mut self, detail: serde_json::Value) -> Self {
        self.detail = detail;
        self
    }
}

fn parse_role(text: &str, what: impl FnOnce() -> String) -> Result<Role, StorageError> {
    text.parse()
        .map_err(|e: crate::auth::UnknownRole| StorageError::Corrupt {
            what: what(),
            problem: e.to_string(),
        })
}

impl Store {
    /// Adds user `name` with `role` and the PHC string `password_hash`;
    /// [`StorageError::UserExists`] if the name is taken.
    pub async fn add_user(
        &self,
        name: &str,
        role: Role,
        password_hash: &str,
        actor: &str,
    ) -> Result<(), StorageError> {
        let action = || format!("adding user {name}");
        let mut tx = self.begin_write(&action).await?;
        let now = now_text();
        let inserted = sqlx::query(
            "INSERT INTO users (name, role, password_hash, created_at, updated_at)
             VALUES (?1, ?2, ?3, ?4, ?4)",
        )
        .bind(name)
        .bind(role.as_str())
        .bind(password_hash)
        .bind(&now)
        .execute(&mut *tx)
        .await;
        match inserted {
            Ok(_) => {}
            Err(sqlx::Error::Database(e)) if e.is_unique_violation() => {
                return Err(StorageError::UserExists {
                    name: name.to_owned(),
                });
            }
            Err(e) => return Err(StorageError::query(action(), e)),
        }
        let audit = NewAudit::new(actor, "user.add", format!("user:{name}"))
            .with_detail(serde_json::json!({ "role": role.as_str() }));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await
    }

    /// Replaces the password of `name` and ends its sessions; `false` if there is no such
    /// user.
    pub async fn set_password(
        &self,
        name: &str,
        password_hash: &str,
        actor: &str,
    ) -> Result<bool, StorageError> {
        let action = || format!("setting the password of user {name}");
        let mut tx = self.begin_write(&action).await?;
        let changed =
            sqlx::query("UPDATE users SET password_hash = ?, updated_at = ? WHERE name = ?")
                .bind(password_hash)
                .bind(now_text())
                .bind(name)
                .execute(&mut *tx)
                .await
                .map_err(|e| StorageError::query(action(), e))?
                .rows_affected();
        if changed == 0 {
            return Ok(false);
        }
        let ended = sqlx::query("DELETE FROM sessions WHERE user_name = ?")
            .bind(name)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?
            .rows_affected();
        let audit = NewAudit::new(actor, "user.passwd", format!("user:{name}"))
            .with_detail(serde_json::json!({ "sessions_ended": ended }));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(true)
    }

    /// Removes user `name` (its sessions go with it); `false` if there is no such user.
    pub async fn remove_user(&self, name: &str, actor: &str) -> Result<bool, StorageError> {
        let action = || format!("removing user {name}");
        let mut tx = self.begin_write(&action).await?;
        let removed = sqlx::query("DELETE FROM users WHERE name = ?")
            .bind(name)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?
            .rows_affected();
        if removed == 0 {
            return Ok(false);
        }
        let audit = NewAudit::new(actor, "user.remove", format!("user:{name}"));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(true)
    }

    /// User `name`, if there is one.
    pub async fn find_user(&self, name: &str) -> Result<Option<UserRecord>, StorageError> {
        let what = || format!("looking up user {name}");
        let row: Option<(String, String, String)> =
            sqlx::query_as("SELECT name, role, password_hash FROM users WHERE name = ?")
                .bind(name)
                .fetch_optional(&self.pool)
                .await
                .map_err(|e| StorageError::query(what(), e))?;
        row.map(|(name, role, password_hash)| {
            Ok(UserRecord {
                role: parse_role(&role, || format!("role of user {name}"))?,
                name,
                password_hash,
            })
        })
        .transpose()
    }

    /// Every user, by name.
    pub async fn users(&self) -> Result<Vec<UserView>, StorageError> {
        sqlx::query_as("SELECT name, role, created_at, updated_at FROM users ORDER BY name")
            .fetch_all(&self.pool)
            .await
            .map_err(|e| StorageError::query("listing users", e))
    }

    /// Is there any user, or any token not revoked? (A station without either cannot be
    /// reached by anybody but anonymous clients.)
    pub async fn has_credentials(&self) -> Result<bool, StorageError> {
        sqlx::query_scalar(
            "SELECT EXISTS (SELECT 1 FROM users)
                 OR EXISTS (SELECT 1 FROM api_tokens WHERE revoked_at IS NULL)",
        )
        .fetch_one(&self.pool)
        .await
        .map_err(|e| StorageError::query("looking for users and tokens", e))
    }

    /// Records a new API token whose secret hashes to `secret_hash` (SHA-256) and returns its
    /// id.
    pub async fn create_token(
        &self,
        role: Role,
        label: &str,
        secret_hash: &[u8; 32],
        actor: &str,
    ) -> Result<i64, StorageError> {
        let action = || format!("creating an API token labelled {label:?}");
        let mut tx = self.begin_write(&action).await?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO api_tokens (role, label, secret_hash, created_by, created_at)
             VALUES (?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(role.as_str())
        .bind(label)
        .bind(&secret_hash[..])
        .bind(actor)
        .bind(now_text())
        .fetch_one(&mut *tx)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let audit = NewAudit::new(actor, "token.create", format!("token:{id}"))
            .with_detail(serde_json::json!({ "role": role.as_str(), "label": label }));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(id)
    }

    /// Token `id` if it exists and is not revoked: its role and its secret's SHA-256.
    pub async fn find_live_token(&self, id: i64) -> Result<Option<(Role, Vec<u8>)>, StorageError> {
        let row: Option<(String, Vec<u8>)> = sqlx::query_as(
            "SELECT role, secret_hash FROM api_tokens WHERE id = ? AND revoked_at IS NULL",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| StorageError::query(format!("looking up API token {id}"), e))?;
        row.map(|(role, hash)| Ok((parse_role(&role, || format!("role of token {id}"))?, hash)))
            .transpose()
    }

    /// Revokes token `id`.
    pub async fn revoke_token(&self, id: i64, actor: &str) -> Result<RevokeOutcome, StorageError> {
        let action = || format!("revoking API token {id}");
        let mut tx = self.begin_write(&action).await?;
        let row: Option<(Option<String>,)> =
            sqlx::query_as("SELECT revoked_at FROM api_tokens WHERE id = ?")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        match row {
            None => return Ok(RevokeOutcome::Unknown),
            Some((Some(at),)) => return Ok(RevokeOutcome::AlreadyRevoked(at)),
            Some((None,)) => {}
        }
        sqlx::query("UPDATE api_tokens SET revoked_at = ? WHERE id = ?")
            .bind(now_text())
            .bind(id)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let audit = NewAudit::new(actor, "token.revoke", format!("token:{id}"));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(RevokeOutcome::Revoked)
    }

    /// Every token, by id (never a secret).
    pub async fn tokens(&self) -> Result<Vec<TokenView>, StorageError> {
        sqlx::query_as(
            "SELECT id, role, label, created_by, created_at, revoked_at FROM api_tokens ORDER BY id",
        )
        .fetch_all(&self.pool)
        .await
        .map_err(|e| StorageError::query("listing API tokens", e))
    }

    /// Opens a session of `user_name` (a login) until `expires_at`; `id_hash` is the SHA-256
    /// of the id the cookie carries. Audited as `login` by `user:<name>`.
    pub async fn create_session(
        &self,
        id_hash: &[u8; 32],
        user_name: &str,
        csrf_token: &str,
        expires_at: chrono::DateTime<chrono::Utc>,
        detail: serde_json::Value,
    ) -> Result<(), StorageError> {
        let action = || format!("opening a session of user {user_name}");
        let mut tx = self.begin_write(&action).await?;
        sqlx::query(
            "INSERT INTO sessions (id_hash, user_name, csrf_token, created_at, expires_at)
             VALUES (?, ?, ?, ?, ?)",
        )
        .bind(&id_hash[..])
        .bind(user_name)
        .bind(csrf_token)
        .bind(now_text())
        .bind(timestamp_text(expires_at))
        .execute(&mut *tx)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let actor = format!("user:{user_name}");
        let audit = NewAudit::new(&actor, "login", format!("user:{user_name}")).with_detail(detail);
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await
    }

    /// The live session whose id hashes to `id_hash`, if there is one.
    pub async fn find_session(
        &self,
        id_hash: &[u8; 32],
    ) -> Result<Option<SessionRecord>, StorageError> {
        let row: Option<(String, String, String, String)> = sqlx::query_as(
            "SELECT s.user_name, u.role, s.csrf_token, s.expires_at
             FROM sessions s JOIN users u ON u.name = s.user_name
             WHERE s.id_hash = ? AND s.expires_at > ?",
        )
        .bind(&id_hash[..])
        .bind(now_text())
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| StorageError::query("looking up a session", e))?;
        row.map(|(user_name, role, csrf_token, expires_at)| {
            Ok(SessionRecord {
                role: parse_role(&role, || format!("role of user {user_name}"))?,
                user_name,
                csrf_token,
                expires_at,
            })
        })
        .transpose()
    }

    /// Ends the session whose id hashes to `id_hash` (a logout by `actor`); `false` if there
    /// was none.
    pub async fn delete_session(
        &self,
        id_hash: &[u8; 32],
        actor: &str,
    ) -> Result<bool, StorageError> {
        let action = || "ending a session".to_owned();
        let mut tx = self.begin_write(&action).await?;
        let user: Option<String> =
            sqlx::query_scalar("DELETE FROM sessions WHERE id_hash = ? RETURNING user_name")
                .bind(&id_hash[..])
                .fetch_optional(&mut *tx)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        let Some(user) = user else {
            return Ok(false);
        };
        let audit = NewAudit::new(actor, "logout", format!("user:{user}"));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(true)
    }

    /// Deletes every expired session; returns how many.
    pub async fn expire_sessions(&self) -> Result<u64, StorageError> {
        sqlx::query("DELETE FROM sessions WHERE expires_at <= ?")
            .bind(now_text())
            .execute(&self.pool)
            .await
            .map(|done| done.rows_affected())
            .map_err(|e| StorageError::query("deleting expired sessions", e))
    }

    /// Appends `entry` to the audit log on its own and returns its id (for what is not a
    /// store mutation; the mutations here append theirs in their own transaction).
    pub async fn append_audit(&self, entry: &NewAudit<'_>) -> Result<i64, StorageError> {
        let action = || format!("recording {} by {}", entry.action, entry.actor);
        let mut tx = self.begin_write(&action).await?;
        let id = insert_audit(&mut tx, entry, &action).await?;
        commit(tx, &action).await?;
        Ok(id)
    }

    /// At most `limit` audit rows with id > `after`, oldest first.
    pub async fn audit(&self, after: i64, limit: u32) -> Result<Vec<AuditEntry>, StorageError> {
        let rows: Vec<(i64, String, String, String, String, String)> = sqlx::query_as(
            "SELECT id, at, actor, action, target, detail FROM audit_log
             WHERE id > ? ORDER BY id LIMIT ?",
        )
        .bind(after)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await
        .map_err(|e| StorageError::query("reading the audit log", e))?;
        rows.into_iter()
            .map(|(id, at, actor, action, target, detail)| {
                let detail = serde_json::from_str(&detail).map_err(|e| StorageError::Corrupt {
                    what: format!("detail of audit row {id}"),
                    problem: e.to_string(),
                })?;
                Ok(AuditEntry {
                    id,
                    at,
                    actor,
                    action,
                    target,
                    detail,
                })
            })
            .collect()
    }

    /// Adds a note to device `serial` by `actor`; [`StorageError::UnknownDevice`] if the
    /// station never saw it, [`StorageError::InvalidRecord`] if the text is empty or longer
    /// than [`MAX_NOTE_BYTES`].
    pub async fn add_device_note(
        &self,
        serial: &SerialNumber,
        text: &str,
        actor: &str,
    ) -> Result<DeviceNote, StorageError> {
        if text.trim().is_empty() || text.len() > MAX_NOTE_BYTES {
            return Err(StorageError::InvalidRecord {
                what: format!("note on device {serial}"),
                problem: format!(
                    "{} bytes; a note has 1 to {MAX_NOTE_BYTES} bytes and is not blank",
                    text.len()
                ),
            });
        }
        let action = || format!("adding a note to device {serial}");
        let mut tx = self.begin_write(&action).await?;
        let inserted = sqlx::query_as::<_, DeviceNote>(
            "INSERT INTO device_notes (serial, author, text, created_at) VALUES (?, ?, ?, ?)
             RETURNING id, serial, author, text, created_at",
        )
        .bind(serial.as_str())
        .bind(actor)
        .bind(text)
        .bind(now_text())
        .fetch_one(&mut *tx)
        .await;
        let note = match inserted {
            Ok(note) => note,
            Err(sqlx::Error::Database(e)) if e.is_foreign_key_violation() => {
                return Err(StorageError::UnknownDevice {
                    serial: serial.clone(),
                });
            }
            Err(e) => return Err(StorageError::query(action(), e)),
        };
        let audit = NewAudit::new(actor, "device.note", format!("device:{serial}"))
            .with_detail(serde_json::json!({ "note_id": note.id, "bytes": text.len() }));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(note)
    }

    /// The notes of device `serial`, oldest first.
    pub async fn device_notes(
        &self,
        serial: &SerialNumber,
    ) -> Result<Vec<DeviceNote>, StorageError> {
        sqlx::query_as(
            "SELECT id, serial, author, text, created_at FROM device_notes
             WHERE serial = ? ORDER BY id",
        )
        .bind(serial.as_str())
        .fetch_all(&self.pool)
        .await
        .map_err(|e| StorageError::query(format!("reading the notes of device {serial}"), e))
    }
}

/// Appends `entry` inside `tx`; returns its id.
pub(super) async fn insert_audit(
    tx: &mut Transaction<'static, Sqlite>,
    entry: &NewAudit<'_>,
    action: &(dyn Fn() -> String + Sync),
) -> Result<i64, StorageError> {
    sqlx::query_scalar(
        "INSERT INTO audit_log (at, actor, action, target, detail) VALUES (?, ?, ?, ?, ?)
         RETURNING id",
    )
    .bind(now_text())
    .bind(entry.actor)
    .bind(entry.action)
    .bind(&entry.target)
    .bind(entry.detail.to_string())
    .fetch_one(&mut **tx)
    .await
    .map_err(|e| StorageError::query(format!("{} (audit row)", action()), e))
}

pub(super) async fn commit(
    tx: Transaction<'static, Sqlite>,
    action: &(dyn Fn() -> String + Sync),
) -> Result<(), StorageError> {
    tx.commit()
        .await
        .map_err(|e| StorageError::query(action(), e))
}
