-- no-transaction
-- Run lifecycle: status 'interrupted' and the run lease.
--
-- A run now holds a lease while it is running: the host and pid of the station process
-- (`lease_host`, `lease_pid`, fixed when the run begins), its last heartbeat (`heartbeat_at`)
-- and when the lease runs out unless renewed (`lease_expires_at`). A station that starts
-- marks every running run whose lease has expired (or that has none: runs begun before this
-- migration) 'interrupted', keeping its partial measurements and events; see
-- `Store::interrupt_expired_runs`.
--
-- SQLite cannot alter a CHECK constraint, so `runs` is rebuilt (new table, copy, drop,
-- rename: https://sqlite.org/lang_altertable.html#otheralter). That needs foreign keys off,
-- which SQLite ignores inside a transaction; hence `-- no-transaction` above and an explicit
-- transaction here, checked with `PRAGMA foreign_key_check` before it commits. The triggers
-- of other tables that name `runs` are dropped first and re-created unchanged at the end (a
-- rename re-checks every trigger, and these would name a missing table in between); the
-- index and the triggers of `runs` itself go with the old table and are re-created here.

PRAGMA foreign_keys = OFF;

BEGIN IMMEDIATE;

DROP TRIGGER measurements_only_while_running;
DROP TRIGGER coefficient_sets_only_from_running_run;
DROP TRIGGER sensor_sets_only_from_running_run;
DROP TRIGGER sensor_parameters_only_while_running;
DROP TRIGGER sensor_segments_only_while_running;

CREATE TABLE runs_new (
    id                    INTEGER PRIMARY KEY,
    serial                TEXT NOT NULL REFERENCES devices (serial),
    procedure             TEXT NOT NULL,
    started_at            TEXT NOT NULL,
    ended_at              TEXT,
    status                TEXT NOT NULL
                          CHECK (status IN ('running', 'passed', 'failed', 'aborted', 'interrupted')),
    reason                TEXT,
    station_id            TEXT NOT NULL,
    operator              TEXT NOT NULL,
    config_toml           TEXT NOT NULL,
    reference_instrument  TEXT NOT NULL,
    reference_certificate TEXT NOT NULL,
    reference_value_v     REAL NOT NULL,
    reference_u_v         REAL NOT NULL,
    software_version      TEXT NOT NULL,
    board                 TEXT NOT NULL,
    lease_host            TEXT,
    lease_pid             INTEGER CHECK (lease_pid IS NULL OR lease_pid > 0),
    heartbeat_at          TEXT,
    lease_expires_at      TEXT,
    CHECK ((status = 'running') = (ended_at IS NULL)),
    CHECK (status IN ('failed', 'aborted', 'interrupted') OR reason IS NULL),
    CHECK (status <> 'interrupted' OR reason IS NOT NULL),
    -- A lease is whole or absent (absent only on runs begun before this migration).
    CHECK ((lease_host IS NULL) = (lease_pid IS NULL)
       AND (lease_host IS NULL) = (heartbeat_at IS NULL)
       AND (lease_host IS NULL) = (lease_expires_at IS NULL))
) STRICT;

INSERT INTO runs_new (id, serial, procedure, started_at, ended_at, status, reason, station_id,
                      operator, config_toml, reference_instrument, reference_certificate,
                      reference_value_v, reference_u_v, software_version, board)
SELECT id, serial, procedure, started_at, ended_at, status, reason, station_id,
       operator, config_toml, reference_instrument, reference_certificate,
       reference_value_v, reference_u_v, software_version, board
FROM runs;

DROP TABLE runs;

ALTER TABLE runs_new RENAME TO runs;

CREATE INDEX runs_by_serial ON runs (serial, started_at);

CREATE INDEX runs_running ON runs (status) WHERE status = 'running';

CREATE TRIGGER runs_no_delete BEFORE DELETE ON runs
BEGIN SELECT RAISE(ABORT, 'runs are never deleted'); END;

-- A run changes only while running, and then only its status, ended_at and reason and its
-- lease's heartbeat and expiry (never who holds the lease).
CREATE TRIGGER runs_frozen_once_finished BEFORE UPDATE ON runs
WHEN OLD.status <> 'running'
  OR NEW.id IS NOT OLD.id
  OR NEW.serial IS NOT OLD.serial
  OR NEW.procedure IS NOT OLD.procedure
  OR NEW.started_at IS NOT OLD.started_at
  OR NEW.station_id IS NOT OLD.station_id
  OR NEW.operator IS NOT OLD.operator
  OR NEW.config_toml IS NOT OLD.config_toml
  OR NEW.reference_instrument IS NOT OLD.reference_instrument
  OR NEW.reference_certificate IS NOT OLD.reference_certificate
  OR NEW.reference_value_v IS NOT OLD.reference_value_v
  OR NEW.reference_u_v IS NOT OLD.reference_u_v
  OR NEW.software_version IS NOT OLD.software_version
  OR NEW.board IS NOT OLD.board
  OR NEW.lease_host IS NOT OLD.lease_host
  OR NEW.lease_pid IS NOT OLD.lease_pid
BEGIN SELECT RAISE(ABORT, 'a run changes only its status, ended_at, reason and lease heartbeat, and only while running'); END;

-- The triggers of other tables that name runs, as they were.
CREATE TRIGGER measurements_only_while_running BEFORE INSERT ON measurements
WHEN (SELECT status FROM runs WHERE id = NEW.run_id) IS NOT 'running'
BEGIN SELECT RAISE(ABORT, 'measurements are recorded only while their run is running'); END;

CREATE TRIGGER coefficient_sets_only_from_running_run BEFORE INSERT ON coefficient_sets
WHEN NOT EXISTS (SELECT 1 FROM runs WHERE id = NEW.run_id AND status = 'running' AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'a coefficient set comes from a running run of the same serial'); END;

CREATE TRIGGER sensor_sets_only_from_running_run BEFORE INSERT ON sensor_sets
WHEN NOT EXISTS (SELECT 1 FROM runs WHERE id = NEW.run_id AND status = 'running' AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'a sensor set comes from a running run of the same serial'); END;

CREATE TRIGGER sensor_parameters_only_while_running BEFORE INSERT ON sensor_parameters
WHEN NOT EXISTS (SELECT 1 FROM sensor_sets s JOIN runs r ON r.id = s.run_id
                 WHERE s.id = NEW.set_id AND r.status = 'running')
BEGIN SELECT RAISE(ABORT, 'sensor parameters are recorded only while their run is running'); END;

CREATE TRIGGER sensor_segments_only_while_running BEFORE INSERT ON sensor_segments
WHEN (SELECT status FROM runs WHERE id = NEW.run_id) IS NOT 'running'
BEGIN SELECT RAISE(ABORT, 'sensor segments are recorded only while their run is running'); END;

PRAGMA foreign_key_check;

COMMIT;

PRAGMA foreign_keys = ON;
