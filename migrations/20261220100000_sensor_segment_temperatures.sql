-- The temperatures recorded with each sensor sample (issue 13): per sample the nominal volts
-- of the accelerometers' and the gyros' temperature channels (`thermal.accel_temperature_channel`,
-- `thermal.gyro_temperature_channel`), two little-endian f64 per sample. NULL for a segment
-- recorded without them (a board without either channel, a run stored before this column):
-- `strapcal export RUN --samples` leaves its temperature cells empty (docs/sensor-csv.md).

ALTER TABLE sensor_segments ADD COLUMN temperatures BLOB
    CHECK (temperatures IS NULL OR length(temperatures) = 16 * samples);
