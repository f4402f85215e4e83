-- agdrp schema, version 2 (PostgreSQL dialect; migrations/sqlite/0002_recovery.sql is the same).
-- Crash recovery: a trip left open by a crash is closed at the next start with the outcome
-- 'interrupted', unless its vehicle resumes it (`Resume`), for which the trip keeps the SHA-256
-- of its session token (the token itself is never stored; it is 256 random bits, so the digest
-- cannot be turned back into it).

ALTER TABLE trips DROP CONSTRAINT trips_outcome_check;
ALTER TABLE trips ADD CONSTRAINT trips_outcome_check
    CHECK (outcome IN ('arrived', 'detached', 'silent', 'shutdown', 'interrupted'));

ALTER TABLE trips ADD COLUMN token_sha256 TEXT;

-- The trips and policy versions still open: what a start-up reconciliation looks at.
CREATE INDEX trips_open ON trips (id) WHERE ended_at_ms IS NULL;
CREATE INDEX policy_versions_open ON policy_versions (id) WHERE unloaded_at_ms IS NULL;
