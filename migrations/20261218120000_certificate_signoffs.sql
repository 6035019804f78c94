-- Calibration certificate sign-offs (issue 12, item 6): an engineer authorizes the
-- certificate of a passed run, once. `sha256` is the hash the engineer signed: the SHA-256 of
-- the run's stored coefficient sets as canonical JSON (docs/http.md, "Calibration
-- certificates"); a certificate whose stored sets no longer hash to it is shown invalid.
-- Append-only, like the audit row written in the same transaction.

CREATE TABLE certificate_signoffs (
    id                 INTEGER PRIMARY KEY,
    run_id             INTEGER NOT NULL UNIQUE REFERENCES runs (id),
    certificate_number TEXT NOT NULL CHECK (length(certificate_number) > 0),
    -- The audit actor: `user:erin` or `token:3`.
    signed_by          TEXT NOT NULL CHECK (signed_by GLOB 'user:?*' OR signed_by GLOB 'token:?*'),
    -- The signer's role at the time (only engineers may sign).
    signed_role        TEXT NOT NULL CHECK (signed_role = 'engineer'),
    signed_at          TEXT NOT NULL,
    sha256             TEXT NOT NULL CHECK (length(sha256) = 64 AND sha256 NOT GLOB '*[^0-9a-f]*')
) STRICT;

CREATE TRIGGER certificate_signoffs_only_passed BEFORE INSERT ON certificate_signoffs
WHEN (SELECT status FROM runs WHERE id = NEW.run_id) IS NOT 'passed'
BEGIN SELECT RAISE(ABORT, 'only the certificate of a passed run can be signed off'); END;

CREATE TRIGGER certificate_signoffs_no_update BEFORE UPDATE ON certificate_signoffs
BEGIN SELECT RAISE(ABORT, 'certificate sign-offs are append-only: UPDATE refused'); END;

CREATE TRIGGER certificate_signoffs_no_delete BEFORE DELETE ON certificate_signoffs
BEGIN SELECT RAISE(ABORT, 'certificate sign-offs are append-only: DELETE refused'); END;
