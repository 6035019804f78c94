-- Recorded sensor segments (static positions and rate-table segments) of a run: the spec of
-- each segment and its raw samples, so the sensor fits can be redone offline
-- (`strapcal export RUN_ID --samples FILE.csv`, docs/sensor-csv.md). Append-only, like the
-- rest of the history, and recorded only while the run is running.

CREATE TABLE sensor_segments (
    run_id  INTEGER NOT NULL REFERENCES runs (id),
    segment INTEGER NOT NULL CHECK (segment BETWEEN 0 AND 4294967295),
    use     TEXT NOT NULL CHECK (use IN ('fit', 'verify')),
    -- Gravity direction in the block frame (unit, pointing down).
    down_x  REAL NOT NULL,
    down_y  REAL NOT NULL,
    down_z  REAL NOT NULL,
    -- North in the block frame (unit, orthogonal to down).
    north_x REAL NOT NULL,
    north_y REAL NOT NULL,
    north_z REAL NOT NULL,
    -- Table rate, block frame, rad/s, relative to the Earth (all zero: static segment).
    rate_x  REAL NOT NULL,
    rate_y  REAL NOT NULL,
    rate_z  REAL NOT NULL,
    samples INTEGER NOT NULL CHECK (samples >= 2),
    -- Six little-endian f64 per sample: specific force x, y, z (m/s²), then angular rate
    -- x, y, z (rad/s), block frame.
    data    BLOB NOT NULL CHECK (length(data) = 48 * samples),
    PRIMARY KEY (run_id, segment)
) STRICT;

CREATE TRIGGER sensor_segments_no_update BEFORE UPDATE ON sensor_segments
BEGIN SELECT RAISE(ABORT, 'sensor segments are append-only: UPDATE refused'); END;

CREATE TRIGGER sensor_segments_no_delete BEFORE DELETE ON sensor_segments
BEGIN SELECT RAISE(ABORT, 'sensor segments are append-only: DELETE refused'); END;

CREATE TRIGGER sensor_segments_only_while_running BEFORE INSERT ON sensor_segments
WHEN (SELECT status FROM runs WHERE id = NEW.run_id) IS NOT 'running'
BEGIN SELECT RAISE(ABORT, 'sensor segments are recorded only while their run is running'); END;
