-- agdrp schema, version 2 (PostgreSQL dialect; migrations/sqlite/0002_interrupted.sql is the same).
-- A trip left open by a crash is closed at the next start with the outcome 'interrupted'.

ALTER TABLE trips DROP CONSTRAINT trips_outcome_check;
ALTER TABLE trips ADD CONSTRAINT trips_outcome_check
    CHECK (outcome IN ('arrived', 'detached', 'silent', 'shutdown', 'interrupted'));

-- The trips and policy versions still open: what a start-up reconciliation looks at.
CREATE INDEX trips_open ON trips (id) WHERE ended_at_ms IS NULL;
CREATE INDEX policy_versions_open ON policy_versions (id) WHERE unloaded_at_ms IS NULL;
