-- Users, API tokens, login sessions, the audit log, and device notes (the first route behind
-- a role). See docs/http.md, "Users, roles and tokens".
--
-- Secrets are never stored: a user's password as its argon2id PHC string, an API token's and
-- a session id's secret as its SHA-256. The audit log is append-only like the calibration
-- history (triggers below); so are device notes.

CREATE TABLE users (
    name          TEXT PRIMARY KEY
                  CHECK (length(name) BETWEEN 1 AND 64
                         AND substr(name, 1, 1) GLOB '[a-z0-9]'
                         AND name NOT GLOB '*[^a-z0-9._-]*'),
    role          TEXT NOT NULL CHECK (role IN ('viewer', 'operator', 'engineer')),
    -- PHC string, `$argon2id$v=19$m=…,t=…,p=…$salt$hash`.
    password_hash TEXT NOT NULL CHECK (password_hash LIKE '$argon2id$%'),
    created_at    TEXT NOT NULL,
    updated_at    TEXT NOT NULL
) STRICT;

CREATE TABLE api_tokens (
    id          INTEGER PRIMARY KEY,
    role        TEXT NOT NULL CHECK (role IN ('viewer', 'operator', 'engineer')),
    label       TEXT NOT NULL CHECK (length(label) BETWEEN 1 AND 200),
    -- SHA-256 of the token's secret part (32 bytes).
    secret_hash BLOB NOT NULL CHECK (length(secret_hash) = 32),
    -- The actor that created it, e.g. `cli:alice`.
    created_by  TEXT NOT NULL,
    created_at  TEXT NOT NULL,
    revoked_at  TEXT
) STRICT;

-- A token changes only once: when it is revoked.
CREATE TRIGGER api_tokens_only_revoked BEFORE UPDATE ON api_tokens
WHEN OLD.revoked_at IS NOT NULL
  OR NEW.revoked_at IS NULL
  OR NEW.id IS NOT OLD.id
  OR NEW.role IS NOT OLD.role
  OR NEW.label IS NOT OLD.label
  OR NEW.secret_hash IS NOT OLD.secret_hash
  OR NEW.created_by IS NOT OLD.created_by
  OR NEW.created_at IS NOT OLD.created_at
BEGIN SELECT RAISE(ABORT, 'an API token changes only by being revoked, once'); END;

-- `strapcal serve` asks whether any live token exists.
CREATE INDEX api_tokens_live ON api_tokens (id) WHERE revoked_at IS NULL;

CREATE TRIGGER api_tokens_no_delete BEFORE DELETE ON api_tokens
BEGIN SELECT RAISE(ABORT, 'API tokens are revoked, never deleted'); END;

CREATE TABLE sessions (
    -- SHA-256 of the session id the cookie carries (32 bytes).
    id_hash    BLOB PRIMARY KEY CHECK (length(id_hash) = 32),
    user_name  TEXT NOT NULL REFERENCES users (name) ON DELETE CASCADE,
    -- The synchronizer token the session's form and JSON posts must carry.
    csrf_token TEXT NOT NULL CHECK (length(csrf_token) >= 32),
    created_at TEXT NOT NULL,
    expires_at TEXT NOT NULL CHECK (expires_at > created_at)
) STRICT, WITHOUT ROWID;

CREATE INDEX sessions_by_user ON sessions (user_name);
CREATE INDEX sessions_by_expiry ON sessions (expires_at);

CREATE TABLE audit_log (
    id     INTEGER PRIMARY KEY,
    at     TEXT NOT NULL,
    -- `user:alice`, `token:3` or `cli:<os user>`.
    actor  TEXT NOT NULL CHECK (actor GLOB 'user:?*' OR actor GLOB 'token:?*' OR actor GLOB 'cli:?*'),
    -- What was done, e.g. `user.add`, `token.revoke`, `login`, `device.note`.
    action TEXT NOT NULL CHECK (length(action) > 0),
    -- What it was done to, e.g. `user:bob`, `token:3`, `device:SB-001`.
    target TEXT NOT NULL,
    detail TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(detail))
) STRICT;

CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log
BEGIN SELECT RAISE(ABORT, 'the audit log is append-only: UPDATE refused'); END;

CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log
BEGIN SELECT RAISE(ABORT, 'the audit log is append-only: DELETE refused'); END;

CREATE TABLE device_notes (
    id         INTEGER PRIMARY KEY,
    serial     TEXT NOT NULL REFERENCES devices (serial),
    author     TEXT NOT NULL,
    text       TEXT NOT NULL CHECK (length(text) > 0 AND length(CAST(text AS BLOB)) <= 4096),
    created_at TEXT NOT NULL
) STRICT;

CREATE INDEX device_notes_by_serial ON device_notes (serial, id);

CREATE TRIGGER device_notes_no_update BEFORE UPDATE ON device_notes
BEGIN SELECT RAISE(ABORT, 'device notes are append-only: UPDATE refused'); END;

CREATE TRIGGER device_notes_no_delete BEFORE DELETE ON device_notes
BEGIN SELECT RAISE(ABORT, 'device notes are append-only: DELETE refused'); END;
