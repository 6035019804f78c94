-- Noise recordings streamed to storage as they arrive (issue #9: a 24-hour recording in
-- constant memory). A recording is a header per channel (`noise_recordings`, written when
-- the recording starts) and fixed-size chunks of raw codes (`noise_chunks`, written in
-- batches while it runs). `noise_channels` keeps the analysis of a complete recording and
-- loses its single `codes` blob: the blobs of existing runs are split into chunks here.
--
-- A run that fails or aborts keeps the chunks written so far: a recording with a header and
-- no `noise_channels` row is partial and is never analysed.

CREATE TABLE noise_recordings (
    run_id         INTEGER NOT NULL REFERENCES runs (id),
    channel_index  INTEGER NOT NULL CHECK (channel_index >= 0),
    channel_name   TEXT NOT NULL,
    input          TEXT NOT NULL CHECK (input IN ('zero', 'sensor')),
    rate_hz        REAL NOT NULL CHECK (rate_hz > 0),
    volts_per_code REAL NOT NULL CHECK (volts_per_code > 0),
    -- Samples per chunk; every chunk but the last of a channel holds exactly this many.
    chunk_samples  INTEGER NOT NULL CHECK (chunk_samples >= 1),
    PRIMARY KEY (run_id, channel_index),
    UNIQUE (run_id, channel_name)
) STRICT;

CREATE TABLE noise_chunks (
    run_id        INTEGER NOT NULL,
    channel_index INTEGER NOT NULL,
    -- Chunk number: it holds samples seq·chunk_samples … seq·chunk_samples + samples − 1.
    seq           INTEGER NOT NULL CHECK (seq >= 0),
    samples       INTEGER NOT NULL CHECK (samples >= 1),
    -- One little-endian signed 32-bit ADC code per sample (volts = code · volts_per_code).
    codes         BLOB NOT NULL CHECK (length(codes) = 4 * samples),
    PRIMARY KEY (run_id, channel_index, seq),
    FOREIGN KEY (run_id, channel_index) REFERENCES noise_recordings (run_id, channel_index)
) STRICT;

INSERT INTO noise_recordings (run_id, channel_index, channel_name, input, rate_hz,
                              volts_per_code, chunk_samples)
SELECT run_id, channel_index, channel_name, input, rate_hz, volts_per_code, 16384
FROM noise_channels;

WITH RECURSIVE split (run_id, channel_index, seq) AS (
    SELECT run_id, channel_index, 0 FROM noise_channels
    UNION ALL
    SELECT s.run_id, s.channel_index, s.seq + 1
    FROM split AS s
    JOIN noise_channels AS c ON c.run_id = s.run_id AND c.channel_index = s.channel_index
    WHERE (s.seq + 1) * 16384 < c.samples
)
INSERT INTO noise_chunks (run_id, channel_index, seq, samples, codes)
SELECT s.run_id, s.channel_index, s.seq,
       min(16384, c.samples - s.seq * 16384),
       substr(c.codes, s.seq * 65536 + 1, 4 * min(16384, c.samples - s.seq * 16384))
FROM split AS s
JOIN noise_channels AS c ON c.run_id = s.run_id AND c.channel_index = s.channel_index;

-- The analysis tables again, without the blob (SQLite cannot drop a column under a CHECK):
-- new tables, copies, the old ones dropped children first, then renamed into place.
CREATE TABLE noise_channels_new (
    run_id             INTEGER NOT NULL,
    channel_index      INTEGER NOT NULL CHECK (channel_index >= 0),
    channel_name       TEXT NOT NULL,
    input              TEXT NOT NULL CHECK (input IN ('zero', 'sensor')),
    rate_hz            REAL NOT NULL CHECK (rate_hz > 0),
    -- Samples of the complete recording (the sum of its chunks' samples).
    samples            INTEGER NOT NULL CHECK (samples >= 2),
    volts_per_code     REAL NOT NULL CHECK (volts_per_code > 0),
    -- The fitted model σ²(τ) = Σ C_k τ^k, k = −2 … 2, as a JSON array of 5 numbers (or null).
    model_coefficients TEXT CHECK (model_coefficients IS NULL OR json_valid(model_coefficients)),
    PRIMARY KEY (run_id, channel_index),
    UNIQUE (run_id, channel_name),
    FOREIGN KEY (run_id, channel_index) REFERENCES noise_recordings (run_id, channel_index)
) STRICT;

INSERT INTO noise_channels_new
SELECT run_id, channel_index, channel_name, input, rate_hz, samples, volts_per_code,
       model_coefficients
FROM noise_channels;

CREATE TABLE noise_curve_points_new (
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
    FOREIGN KEY (run_id, channel_index) REFERENCES noise_channels_new (run_id, channel_index)
) STRICT;

INSERT INTO noise_curve_points_new SELECT * FROM noise_curve_points;

CREATE TABLE noise_terms_new (
    run_id        INTEGER NOT NULL,
    channel_index INTEGER NOT NULL,
    term          TEXT NOT NULL CHECK (term IN ('Q', 'N', 'B', 'K', 'R')),
    value         REAL NOT NULL,
    u             REAL NOT NULL,
    unit          TEXT NOT NULL,
    significant   INTEGER NOT NULL CHECK (significant IN (0, 1)),
    PRIMARY KEY (run_id, channel_index, term),
    FOREIGN KEY (run_id, channel_index) REFERENCES noise_channels_new (run_id, channel_index)
) STRICT;

INSERT INTO noise_terms_new SELECT * FROM noise_terms;

DROP TABLE noise_terms;
DROP TABLE noise_curve_points;
DROP TABLE noise_channels;
ALTER TABLE noise_channels_new RENAME TO noise_channels;
ALTER TABLE noise_curve_points_new RENAME TO noise_curve_points;
ALTER TABLE noise_terms_new RENAME TO noise_terms;

CREATE TRIGGER noise_recordings_no_update BEFORE UPDATE ON noise_recordings
BEGIN SELECT RAISE(ABORT, 'noise recordings are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_recordings_no_delete BEFORE DELETE ON noise_recordings
BEGIN SELECT RAISE(ABORT, 'noise recordings are append-only: DELETE refused'); END;

CREATE TRIGGER noise_chunks_no_update BEFORE UPDATE ON noise_chunks
BEGIN SELECT RAISE(ABORT, 'noise recordings are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_chunks_no_delete BEFORE DELETE ON noise_chunks
BEGIN SELECT RAISE(ABORT, 'noise recordings are append-only: DELETE refused'); END;

CREATE TRIGGER noise_channels_no_update BEFORE UPDATE ON noise_channels
BEGIN SELECT RAISE(ABORT, 'noise analyses are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_channels_no_delete BEFORE DELETE ON noise_channels
BEGIN SELECT RAISE(ABORT, 'noise analyses are append-only: DELETE refused'); END;

CREATE TRIGGER noise_curve_points_no_update BEFORE UPDATE ON noise_curve_points
BEGIN SELECT RAISE(ABORT, 'noise curves are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_curve_points_no_delete BEFORE DELETE ON noise_curve_points
BEGIN SELECT RAISE(ABORT, 'noise curves are append-only: DELETE refused'); END;

CREATE TRIGGER noise_terms_no_update BEFORE UPDATE ON noise_terms
BEGIN SELECT RAISE(ABORT, 'noise terms are append-only: UPDATE refused'); END;

CREATE TRIGGER noise_terms_no_delete BEFORE DELETE ON noise_terms
BEGIN SELECT RAISE(ABORT, 'noise terms are append-only: DELETE refused'); END;
