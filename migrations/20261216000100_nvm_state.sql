-- The block's NVM as a transaction (issue #9): what a run left in the block's NVM.
--
-- nvm_state: NULL for a run that never wrote the NVM; 'unverified' from just before the write
-- is sent until the transaction ends (a run that dies mid-write keeps it, which is the truth:
-- the NVM then matches no stored set); 'new' when the written set was read back bit for bit;
-- 'restored' when the set did not verify and the contents read before writing were written
-- back and read back bit for bit.
--
-- nvm_contents: the NVM table read back at the end ('new': the set written, 'restored': the
-- previous contents), as JSON [{"offset_v": …, "gain": …}, …] in channel-index order; NULL
-- when nothing is verified. The device views compare it with the current channel set.
--
-- Runs after 20261216000000 (which rebuilds `runs`), so plain ADD COLUMNs.

ALTER TABLE runs ADD COLUMN nvm_state TEXT
    CHECK (nvm_state IS NULL OR nvm_state IN ('new', 'restored', 'unverified'));

ALTER TABLE runs ADD COLUMN nvm_contents TEXT
    CHECK (nvm_contents IS NULL OR (json_valid(nvm_contents) AND json_type(nvm_contents) = 'array'))
    CHECK ((nvm_contents IS NOT NULL) = (nvm_state IS NOT NULL AND nvm_state IN ('new', 'restored')));

-- The NVM columns change only while the run is running, and never back to NULL (the
-- existing runs_frozen_once_finished trigger already refuses any update of a finished run;
-- this one says so for the NVM columns on its own, whatever becomes of that one).
CREATE TRIGGER runs_nvm_frozen_once_finished BEFORE UPDATE OF nvm_state, nvm_contents ON runs
WHEN (NEW.nvm_state IS NOT OLD.nvm_state OR NEW.nvm_contents IS NOT OLD.nvm_contents)
 AND (OLD.status <> 'running' OR NEW.nvm_state IS NULL)
BEGIN SELECT RAISE(ABORT, 'a run records its NVM state only while running, and never clears it'); END;

CREATE INDEX runs_nvm_by_serial ON runs (serial, started_at) WHERE nvm_state IS NOT NULL;
