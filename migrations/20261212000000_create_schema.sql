-- strapcal station database, schema version 1.
--
-- Timestamps are RFC 3339 UTC text with microseconds and a trailing 'Z', so that text order is
-- time order. History is append-only: coefficient sets, coefficients and measurements can never
-- be updated or deleted (triggers below). The only mutable rows are a run's status / ended_at /
-- reason while it is 'running', a device's descriptive columns, and the current-set pointer.

CREATE TABLE devices (
    serial           TEXT PRIMARY KEY NOT NULL CHECK (length(serial) BETWEEN 1 AND 64),
    first_seen       TEXT NOT NULL,
    firmware_version TEXT NOT NULL,
    channel_names    TEXT NOT NULL CHECK (json_valid(channel_names) AND json_type(channel_names) = 'array'),
    adc_bits         INTEGER NOT NULL CHECK (adc_bits BETWEEN 1 AND 64),
    adc_full_scale_v REAL NOT NULL,
    updated_at       TEXT NOT NULL
) STRICT;

CREATE TABLE runs (
    id                    INTEGER PRIMARY KEY,
    serial                TEXT NOT NULL REFERENCES devices (serial),
    procedure             TEXT NOT NULL,
    started_at            TEXT NOT NULL,
    ended_at              TEXT,
    status                TEXT NOT NULL CHECK (status IN ('running', 'passed', 'failed', 'aborted')),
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
    CHECK ((status = 'running') = (ended_at IS NULL)),
    CHECK (status IN ('failed', 'aborted') OR reason IS NULL)
) STRICT;

CREATE INDEX runs_by_serial ON runs (serial, started_at);

CREATE TABLE measurements (
    id          INTEGER PRIMARY KEY,
    run_id      INTEGER NOT NULL REFERENCES runs (id),
    step        TEXT NOT NULL,
    channel     TEXT,
    name        TEXT NOT NULL,
    value       REAL NOT NULL,
    unit        TEXT NOT NULL,
    u           REAL NOT NULL,
    lower_limit REAL,
    upper_limit REAL,
    verdict     TEXT CHECK (verdict IS NULL OR verdict IN ('pass', 'marginal', 'fail'))
) STRICT;

CREATE INDEX measurements_by_run ON measurements (run_id);

CREATE TABLE run_events (
    id      INTEGER PRIMARY KEY,
    run_id  INTEGER NOT NULL REFERENCES runs (id),
    at      TEXT NOT NULL,
    step    TEXT NOT NULL,
    channel TEXT,
    kind    TEXT NOT NULL,
    message TEXT NOT NULL
) STRICT;

CREATE INDEX run_events_by_run ON run_events (run_id);

CREATE TABLE coefficient_sets (
    id         INTEGER PRIMARY KEY,
    run_id     INTEGER NOT NULL UNIQUE REFERENCES runs (id),
    serial     TEXT NOT NULL REFERENCES devices (serial),
    kind       TEXT NOT NULL CHECK (length(kind) > 0),
    created_at TEXT NOT NULL
) STRICT;

CREATE TABLE coefficients (
    set_id        INTEGER NOT NULL REFERENCES coefficient_sets (id),
    channel_index INTEGER NOT NULL CHECK (channel_index >= 0),
    channel_name  TEXT NOT NULL,
    coefficient   TEXT NOT NULL CHECK (coefficient IN ('offset', 'gain')),
    value         REAL NOT NULL,
    unit          TEXT NOT NULL,
    u             REAL NOT NULL,
    PRIMARY KEY (set_id, channel_index, coefficient),
    CHECK ((coefficient = 'offset' AND unit = 'V') OR (coefficient = 'gain' AND unit = '1'))
) STRICT;

CREATE TABLE current_coefficients (
    serial TEXT NOT NULL REFERENCES devices (serial),
    kind   TEXT NOT NULL,
    set_id INTEGER NOT NULL REFERENCES coefficient_sets (id),
    PRIMARY KEY (serial, kind)
) STRICT;

-- Append-only history.

CREATE TRIGGER coefficient_sets_no_update BEFORE UPDATE ON coefficient_sets
BEGIN SELECT RAISE(ABORT, 'coefficient sets are append-only: UPDATE refused'); END;

CREATE TRIGGER coefficient_sets_no_delete BEFORE DELETE ON coefficient_sets
BEGIN SELECT RAISE(ABORT, 'coefficient sets are append-only: DELETE refused'); END;

CREATE TRIGGER coefficients_no_update BEFORE UPDATE ON coefficients
BEGIN SELECT RAISE(ABORT, 'coefficients are append-only: UPDATE refused'); END;

CREATE TRIGGER coefficients_no_delete BEFORE DELETE ON coefficients
BEGIN SELECT RAISE(ABORT, 'coefficients are append-only: DELETE refused'); END;

CREATE TRIGGER measurements_no_update BEFORE UPDATE ON measurements
BEGIN SELECT RAISE(ABORT, 'measurements are append-only: UPDATE refused'); END;

CREATE TRIGGER measurements_no_delete BEFORE DELETE ON measurements
BEGIN SELECT RAISE(ABORT, 'measurements are append-only: DELETE refused'); END;

CREATE TRIGGER runs_no_delete BEFORE DELETE ON runs
BEGIN SELECT RAISE(ABORT, 'runs are never deleted'); END;

-- A run changes only while running, and then only its status, ended_at and reason.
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
BEGIN SELECT RAISE(ABORT, 'a run changes only its status, ended_at and reason, and only while running'); END;

-- Results are recorded only while the run is running.
CREATE TRIGGER measurements_only_while_running BEFORE INSERT ON measurements
WHEN (SELECT status FROM runs WHERE id = NEW.run_id) IS NOT 'running'
BEGIN SELECT RAISE(ABORT, 'measurements are recorded only while their run is running'); END;

CREATE TRIGGER coefficient_sets_only_from_running_run BEFORE INSERT ON coefficient_sets
WHEN NOT EXISTS (SELECT 1 FROM runs WHERE id = NEW.run_id AND status = 'running' AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'a coefficient set comes from a running run of the same serial'); END;

-- The current-set pointer points at a set of the same serial and kind.
CREATE TRIGGER current_coefficients_consistent_insert BEFORE INSERT ON current_coefficients
WHEN NOT EXISTS (SELECT 1 FROM coefficient_sets WHERE id = NEW.set_id AND serial = NEW.serial AND kind = NEW.kind)
BEGIN SELECT RAISE(ABORT, 'current coefficient set must belong to the same serial and kind'); END;

CREATE TRIGGER current_coefficients_consistent_update BEFORE UPDATE ON current_coefficients
WHEN NOT EXISTS (SELECT 1 FROM coefficient_sets WHERE id = NEW.set_id AND serial = NEW.serial AND kind = NEW.kind)
BEGIN SELECT RAISE(ABORT, 'current coefficient set must belong to the same serial and kind'); END;
