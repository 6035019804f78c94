-- Thermal coefficient sets (issue 13): every sensor-level and channel parameter as a
-- polynomial in temperature, from a run of procedure `thermal`, per device and run.
--
-- `model` is the versioned JSON of strapcal's ThermalSetView (docs/thermal.md): the
-- accelerometer, gyro and channel models (coefficients about T0 with their full covariance),
-- the temperature sensors' calibration against the chamber's reference probe, the points
-- fitted and held out, the hysteresis and the held-out verification. `t_min_c` / `t_max_c`
-- repeat the calibrated range for SQL. Append-only, like the rest of the history; the only
-- mutable rows are the current-set pointers.

CREATE TABLE thermal_sets (
    id         INTEGER PRIMARY KEY,
    run_id     INTEGER NOT NULL UNIQUE REFERENCES runs (id),
    serial     TEXT NOT NULL REFERENCES devices (serial),
    created_at TEXT NOT NULL,
    t_min_c    REAL NOT NULL,
    t_max_c    REAL NOT NULL CHECK (t_max_c > t_min_c),
    model      TEXT NOT NULL CHECK (json_valid(model) AND json_type(model) = 'object')
) STRICT;

CREATE INDEX thermal_sets_by_serial ON thermal_sets (serial, id);

CREATE TABLE current_thermal_sets (
    serial TEXT PRIMARY KEY REFERENCES devices (serial),
    set_id INTEGER NOT NULL REFERENCES thermal_sets (id)
) STRICT;

CREATE TRIGGER thermal_sets_no_update BEFORE UPDATE ON thermal_sets
BEGIN SELECT RAISE(ABORT, 'thermal sets are append-only: UPDATE refused'); END;

CREATE TRIGGER thermal_sets_no_delete BEFORE DELETE ON thermal_sets
BEGIN SELECT RAISE(ABORT, 'thermal sets are append-only: DELETE refused'); END;

CREATE TRIGGER thermal_sets_only_from_running_run BEFORE INSERT ON thermal_sets
WHEN NOT EXISTS (SELECT 1 FROM runs WHERE id = NEW.run_id AND status = 'running' AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'a thermal set comes from a running run of the same serial'); END;

CREATE TRIGGER current_thermal_sets_consistent_insert BEFORE INSERT ON current_thermal_sets
WHEN NOT EXISTS (SELECT 1 FROM thermal_sets WHERE id = NEW.set_id AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'current thermal set must belong to the same serial'); END;

CREATE TRIGGER current_thermal_sets_consistent_update BEFORE UPDATE ON current_thermal_sets
WHEN NOT EXISTS (SELECT 1 FROM thermal_sets WHERE id = NEW.set_id AND serial = NEW.serial)
BEGIN SELECT RAISE(ABORT, 'current thermal set must belong to the same serial'); END;
