-- Models written into blocks (issue 14, docs/nvm.md): every attempt to write a block's NVM
-- image through protocol v2, after a passing `full` or `thermal` run or before an
-- `acceptance` run on a fresh simulated block. `image` is the image as sent (its CRC-32C and
-- length repeated for SQL); `outcome` says whether the block reported it active afterwards
-- ('active') or the write stopped ('failed': the block keeps its previous model, `message`
-- says why). Append-only, like the rest of the history.

CREATE TABLE model_writes (
    id          INTEGER PRIMARY KEY,
    serial      TEXT NOT NULL REFERENCES devices (serial),
    run_id      INTEGER REFERENCES runs (id),
    written_at  TEXT NOT NULL,
    station_id  TEXT NOT NULL,
    outcome     TEXT NOT NULL CHECK (outcome IN ('active', 'failed')),
    slot        INTEGER CHECK (slot IS NULL OR slot IN (0, 1)),
    generation  INTEGER,
    image_len   INTEGER NOT NULL CHECK (image_len >= 0),
    image_crc   INTEGER NOT NULL,
    image       BLOB NOT NULL CHECK (length(image) = image_len),
    write_ms    REAL,
    read_ms     REAL,
    message     TEXT NOT NULL,
    CHECK ((outcome = 'active') = (slot IS NOT NULL AND generation IS NOT NULL))
) STRICT;

CREATE INDEX model_writes_by_serial ON model_writes (serial, id);

CREATE TRIGGER model_writes_no_update BEFORE UPDATE ON model_writes
BEGIN SELECT RAISE(ABORT, 'model writes are append-only: UPDATE refused'); END;

CREATE TRIGGER model_writes_no_delete BEFORE DELETE ON model_writes
BEGIN SELECT RAISE(ABORT, 'model writes are append-only: DELETE refused'); END;
