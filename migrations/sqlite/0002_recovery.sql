-- agdrp schema, version 2 (SQLite dialect; migrations/postgres/0002_recovery.sql is the same).
-- Crash recovery: a trip left open by a crash is closed at the next start with the outcome
-- 'interrupted', unless its vehicle resumes it (`Resume`), for which the trip keeps the SHA-256
-- of its session token (the token itself is never stored; it is 256 random bits, so the digest
-- cannot be turned back into it).
-- SQLite cannot change a CHECK constraint in place: the table is rebuilt, rows and ids kept.

CREATE TABLE trips_v2 (
    id             INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id     TEXT    NOT NULL UNIQUE,
    vehicle_id     TEXT    NOT NULL,
    origin         TEXT    NOT NULL,
    destination    TEXT    NOT NULL,
    attached_at_ms INTEGER NOT NULL,
    ended_at_ms    INTEGER,
    outcome        TEXT CHECK (outcome IN ('arrived', 'detached', 'silent', 'shutdown', 'interrupted')),
    travel_time_s  REAL,
    hops           INTEGER NOT NULL DEFAULT 0,
    token_sha256   TEXT
);
INSERT INTO trips_v2 (id, session_id, vehicle_id, origin, destination, attached_at_ms,
                      ended_at_ms, outcome, travel_time_s, hops)
    SELECT id, session_id, vehicle_id, origin, destination, attached_at_ms,
           ended_at_ms, outcome, travel_time_s, hops
    FROM trips;
DROP TABLE trips;
ALTER TABLE trips_v2 RENAME TO trips;
CREATE INDEX trips_vehicle_id_id ON trips (vehicle_id, id);
CREATE INDEX trips_attached_at_ms ON trips (attached_at_ms);

-- The trips and policy versions still open: what a start-up reconciliation looks at.
CREATE INDEX trips_open ON trips (id) WHERE ended_at_ms IS NULL;
CREATE INDEX policy_versions_open ON policy_versions (id) WHERE unloaded_at_ms IS NULL;
