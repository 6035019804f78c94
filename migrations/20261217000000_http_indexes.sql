-- Bounded work per HTTP request (issue 11): every query the server issues uses an index
-- (tests/station/query_plans.rs checks each one with EXPLAIN QUERY PLAN).
--
-- Serials keep the spelling the block reports, but identity is ASCII case-insensitive: two
-- devices whose serials differ only in case cannot both exist (this index refuses the second),
-- lookups and the prefix search go through it, and the device list is ordered by it.
CREATE UNIQUE INDEX devices_by_serial_nocase ON devices (serial COLLATE NOCASE);

-- The most recent runs of the station (the overview page).
CREATE INDEX runs_by_start ON runs (started_at, id);

-- "Is this coefficient set current?" in every run summary.
CREATE INDEX current_coefficients_by_set ON current_coefficients (set_id);

-- Station-wide counts kept by triggers, so that the overview's status is one row read
-- instead of a count over a growing table.
CREATE TABLE station_counts (
    id      INTEGER PRIMARY KEY CHECK (id = 1),
    devices INTEGER NOT NULL,
    runs    INTEGER NOT NULL
) STRICT;

INSERT INTO station_counts (id, devices, runs)
VALUES (1, (SELECT COUNT(*) FROM devices), (SELECT COUNT(*) FROM runs));

CREATE TRIGGER station_counts_device AFTER INSERT ON devices
BEGIN
    UPDATE station_counts SET devices = devices + 1 WHERE id = 1;
END;

CREATE TRIGGER station_counts_device_gone AFTER DELETE ON devices
BEGIN
    UPDATE station_counts SET devices = devices - 1 WHERE id = 1;
END;

CREATE TRIGGER station_counts_run AFTER INSERT ON runs
BEGIN
    UPDATE station_counts SET runs = runs + 1 WHERE id = 1;
END;
