-- Noise characterization (`--procedure noise`): per run and channel the raw recording, the
-- overlapping Allan and Hadamard curves on the octave grid and the IEEE Std 952 terms.
-- Append-only, like the rest of the history.

CREATE TABLE noise_channels (
    run_id             INTEGER NOT NULL REFERENCES runs (id),
    channel_index      INTEGER NOT NULL CHECK (channel_index >= 0),
    channel_name       TEXT NOT NULL,
    input              TEXT NOT NULL CHECK (input IN ('zero', 'sensor')),
    rate_hz            REAL NOT NULL CHECK (rate_hz > 0),
    samples            INTEGER NOT NULL CHECK (samples >= 2),
    volts_per_code     REAL NOT NULL CHECK (volts_per_code > 0),
    -- The raw recording: one little-endian signed 32-bit ADC code per sample (volts = code ·
    -- volts_per_code), so `strapcal export RUN_ID --samples FILE.csv` can write it back.
    codes              BLOB NOT NULL CHECK (length(codes) = 4 * samples),
    -- The fitted model σ²(τ) = Σ C_k τ^k, k = −2 … 2, as a JSON array of 5 numbers (or null).
    model_coefficients TEXT CHECK (model_coefficients IS NULL OR json_valid(model_coefficients)),
    PRIMARY KEY (run_id, channel_index),
    UNIQUE (run_id, channel_name)
) STRICT;

CREATE TABLE noise_curve_points (
    run_id        INTEGER NOT NULL,
    channel_index INTEGER NOT NULL,
    kind          TEXT NOT NULL CHECK (kind IN ('allan', 'hadamard')),
    m             INTEGER NOT NULL CHECK (m >= 1),
    tau_s         REAL NOT NULL,
    dev           REAL NOT NULL,
    ci_low        REAL,
    ci_high       REAL,
    n_terms       INTEGER NOT NULL,
    edf           REAL NOT NULL,
    confidence    REAL NOT NULL,
    PRIMARY KEY (run_id, channel_index, kind, m),
    FOREIGN KEY (run_id, channel_index) REFERENCES noise_channels (run_id, channel_index)
) STRICT;

CREATE TABLE noise_terms (
    run_id        INTEGER NOT NULL,
    channel_index INTEGER NOT NULL,
    term          TEXT NOT NULL CHECK (term IN ('Q', 'N', 'B', 'K', 'R')),
    value         REAL NOT NULL,
    u             REAL NOT NULL,
    unit          TEXT NOT NULL,
    significant   INTEGER NOT NULL CHECK (significant IN (0, 1)),
    PRIMARY KEY (run_id, channel_index, term),
    FOREIGN KEY (run_id, channel_index) REFERENCES noise_channels (run_id, channel_index)
) STRICT;

CREATE TRIGGER noise_channels_no_update BEFORE UPDATE ON noise_channels
BEGIN SELECT RAISE(ABORT, 'noise recordings are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_channels_no_delete BEFORE DELETE ON noise_channels
BEGIN SELECT RAISE(ABORT, 'noise recordings are append-only: DELETE refused'); END;

CREATE TRIGGER noise_curve_points_no_update BEFORE UPDATE ON noise_curve_points
BEGIN SELECT RAISE(ABORT, 'noise curves are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_curve_points_no_delete BEFORE DELETE ON noise_curve_points
BEGIN SELECT RAISE(ABORT, 'noise curves are append-only: DELETE refused'); END;

CREATE TRIGGER noise_terms_no_update BEFORE UPDATE ON noise_terms
BEGIN SELECT RAISE(ABORT, 'noise terms are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_terms_no_delete BEFORE DELETE ON noise_terms
BEGIN SELECT RAISE(ABORT, 'noise terms are append-only: DELETE refused'); END;
