-- Which channel set each accelerometer / gyro set was fitted against (issue 12: a sensor set
-- is "stale" when the device's current channel set is no longer that one).
--
-- A sensor-level fit works on readings corrected by a channel set: in a `full` run the run's
-- own (just calibrated) channel set, in an `accel` / `gyro` run the device's current channel
-- set when the run started. One row per sensor set, written in the transaction that stores
-- the set (`Store::finish_run`): `channel_set_id` is the device's current channel set at that
-- moment (the run's own set in a `full` run, which is made current first), NULL if the device
-- had none (the fit then used the uncorrected readings). A table of its own, append-only like
-- `sensor_sets`, so that `sensor_sets` stays untouched by this migration.

CREATE TABLE sensor_set_channel_sets (
    set_id         INTEGER PRIMARY KEY REFERENCES sensor_sets (id),
    channel_set_id INTEGER REFERENCES coefficient_sets (id)
) STRICT;

-- A device's channel sets in order: the backfill below, and the coefficient drift plots.
CREATE INDEX coefficient_sets_by_serial ON coefficient_sets (serial, kind, id);

-- The sets stored before this migration: the newest channel set of the same device created
-- no later than the sensor set (a `full` run's own set has the same creation time and the
-- larger id; leases keep other runs of the device from finishing in between).
INSERT INTO sensor_set_channel_sets (set_id, channel_set_id)
SELECT s.id,
       (SELECT max(cs.id) FROM coefficient_sets cs
        WHERE cs.serial = s.serial AND cs.kind = 'channel' AND cs.created_at <= s.created_at)
FROM sensor_sets s;

CREATE TRIGGER sensor_set_channel_sets_no_update BEFORE UPDATE ON sensor_set_channel_sets
BEGIN SELECT RAISE(ABORT, 'sensor set channel sets are append-only: UPDATE refused'); END;

CREATE TRIGGER sensor_set_channel_sets_no_delete BEFORE DELETE ON sensor_set_channel_sets
BEGIN SELECT RAISE(ABORT, 'sensor set channel sets are append-only: DELETE refused'); END;

-- A channel set of the same device.
CREATE TRIGGER sensor_set_channel_sets_same_device BEFORE INSERT ON sensor_set_channel_sets
WHEN NEW.channel_set_id IS NOT NULL AND NOT EXISTS (
    SELECT 1 FROM sensor_sets s JOIN coefficient_sets cs ON cs.serial = s.serial
    WHERE s.id = NEW.set_id AND cs.id = NEW.channel_set_id)
BEGIN SELECT RAISE(ABORT, 'a sensor set is fitted against a channel set of its own device'); END;
