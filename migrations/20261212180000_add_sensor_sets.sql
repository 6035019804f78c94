-- Sensor-level coefficient sets (accelerometer and gyro triads), per device and run.
--
-- A run of procedure `full` produces a channel set (in coefficient_sets, one per run) and an
-- accelerometer and a gyro set; these live here, at most one per run and kind. `estimate` is
-- the versioned JSON of strapcal's AccelerometerEstimateView / GyroEstimateView (SI units,
-- block frame, full covariance and residuals); sensor_parameters repeats its parameter list
-- row by row so that it can be queried by SQL. Append-only, like the rest of the history; the
-- only mutable rows are the current-set pointers.

CREATE TABLE sensor_sets (
    id         INTEGER PRIMARY KEY,
    run_id     INTEGER NOT NULL REFERENCES runs (id),
    serial     TEXT NOT NULL REFERENCES devices (serial),
    kind       TEXT NOT NULL CHECK (kind IN ('accelerometer', 'gyro')),
    created_at TEXT NOT NULL,
    estimate   TEXT NOT NULL CHECK (json_valid(estimate) AND json_type(estimate) = 'object'),
    UNIQUE (run_id, kind)
) STRICT;

CREATE INDEX sensor_sets_by_serial ON sensor_sets (serial, kind);

-- The estimate's `parameters`, in covariance order (idx 0 first): e.g. S_xx … S_zz, b_x … b_z.
CREATE TABLE sensor_parameters (
    set_id INTEGER NOT NULL REFERENCES sensor_sets (id),
    idx    INTEGER NOT NULL CHECK (idx >= 0),
    name   TEXT NOT NULL CHECK (length(name) > 0),
    unit   TEXT NOT NULL,
    value  REAL NOT NULL,
    u      REAL NOT NULL,
    PRIMARY KEY (set_id, idx),
    UNIQUE (set_id, name)
) STRICT;

CREATE TABLE current_sensor_sets (
    serial TEXT NOT NULL REFERENCES devices (serial),
    kind   TEXT NOT NULL CHECK (kind IN ('accelerometer', 'gyro')),
    set_id INTEGER NOT NULL REFERENCES sensor_sets (id),
    PRIMARY KEY (serial, kind)
) STRICT;

-- Append-only history.

CREATE TRIGGER sensor_sets_no_update BEFORE UPDATE ON sensor_sets
BEGIN SELECT RAISE(ABORT, 'sensor sets are append-only: UPDATE refused'); END;

CREATE TRIGGER sensor_sets_no_delete BEFORE DELETE ON sensor_sets
BEGIN SELECT RAISE(ABORT, 'sensor sets are append-only: DELETE refused'); END;

CREATE TRIGGER sensor_parameters_no_update BEFORE UPDATE ON sensor_parameters
BEGIN SELECT RAISE(ABORT, 'sensor parameters are append-only: UPDATE refused'); END;

CREATE TRIGGER sensor_parameters_no_delete BEFORE DELETE ON sensor_parameters
BEGIN SELECT RAISE(ABORT, 'sensor parameters are append-only: DELETE refused'); END;

-- Results are recorded only while the run is running.
CREATE TRIGGER sensor_sets_only_from_running_run BEFORE INSERT ON sensor_sets
WHEN NOT EXISTS (SELECT 1 FROM runs WHERE id = NEW.run_id AND status = 'running' AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'a sensor set comes from a running run of the same serial'); END;

CREATE TRIGGER sensor_parameters_only_while_running BEFORE INSERT ON sensor_parameters
WHEN NOT EXISTS (SELECT 1 FROM sensor_sets s JOIN runs r ON r.id = s.run_id
                 WHERE s.id = NEW.set_id AND r.status = 'running')
BEGIN SELECT RAISE(ABORT, 'sensor parameters are recorded only while their run is running'); END;

-- The current-set pointer points at a set of the same serial and kind.
CREATE TRIGGER current_sensor_sets_consistent_insert BEFORE INSERT ON current_sensor_sets
WHEN NOT EXISTS (SELECT 1 FROM sensor_sets WHERE id = NEW.set_id AND serial = NEW.serial AND kind = NEW.kind)
BEGIN SELECT RAISE(ABORT, 'current sensor set must belong to the same serial and kind'); END;

CREATE TRIGGER current_sensor_sets_consistent_update BEFORE UPDATE ON current_sensor_sets
WHEN NOT EXISTS (SELECT 1 FROM sensor_sets WHERE id = NEW.set_id AND serial = NEW.serial AND kind = NEW.kind)
BEGIN SELECT RAISE(ABORT, 'current sensor set must belong to the same serial and kind'); END;
