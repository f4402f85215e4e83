-- agdrp schema, version 1 (SQLite dialect; migrations/postgres/0001_init.sql is the same schema).
-- An applied migration is never edited (sqlx checks its checksum): change the schema in a new file.
-- Times are integer milliseconds since the Unix epoch (UTC); durations are seconds (REAL).
-- A non-finite estimate (NaN, infinity) is stored as NULL.

-- One row per attach session: written at attach, completed when the trip ends.
CREATE TABLE trips (
    id             INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id     TEXT    NOT NULL UNIQUE,
    vehicle_id     TEXT    NOT NULL,
    origin         TEXT    NOT NULL,
    destination    TEXT    NOT NULL,
    attached_at_ms INTEGER NOT NULL,
    ended_at_ms    INTEGER,
    outcome        TEXT CHECK (outcome IN ('arrived', 'detached', 'silent', 'shutdown')),
    travel_time_s  REAL,
    hops           INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX trips_vehicle_id_id ON trips (vehicle_id, id);
CREATE INDEX trips_attached_at_ms ON trips (attached_at_ms);

-- One row per next-hop answer.
CREATE TABLE route_decisions (
    id                    INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id            TEXT    NOT NULL,
    vehicle_id            TEXT    NOT NULL,
    slot                  INTEGER NOT NULL,
    decided_at_ms         INTEGER NOT NULL,
    intersection          TEXT    NOT NULL,
    link                  TEXT    NOT NULL,
    estimated_link_s      REAL,
    estimated_remaining_s REAL,
    uncertainty_s         REAL,
    policy                TEXT    NOT NULL,
    latency_us            INTEGER NOT NULL,
    fallback              BOOLEAN NOT NULL DEFAULT FALSE
);
CREATE INDEX route_decisions_vehicle_id_id ON route_decisions (vehicle_id, id);
CREATE INDEX route_decisions_decided_at_ms ON route_decisions (decided_at_ms);
CREATE INDEX route_decisions_session_id ON route_decisions (session_id);

-- One row per policy load; unloaded_at_ms is set when it is swapped out or the server stops.
CREATE TABLE policy_versions (
    id             INTEGER PRIMARY KEY AUTOINCREMENT,
    name           TEXT    NOT NULL,
    algorithm      TEXT    NOT NULL,
    file_sha256    TEXT,
    loaded_at_ms   INTEGER NOT NULL,
    unloaded_at_ms INTEGER
);
CREATE INDEX policy_versions_name_id ON policy_versions (name, id);

-- The BS's per-link estimates, one row per link per snapshot.
CREATE TABLE road_snapshots (
    id            INTEGER PRIMARY KEY AUTOINCREMENT,
    taken_at_ms   INTEGER NOT NULL,
    slot          INTEGER NOT NULL,
    link          TEXT    NOT NULL,
    flow          REAL    NOT NULL,
    capacity      REAL    NOT NULL,
    travel_time_s REAL,
    aoi_slots     REAL    NOT NULL
);
CREATE INDEX road_snapshots_taken_at_ms ON road_snapshots (taken_at_ms);
CREATE INDEX road_snapshots_link_taken_at_ms ON road_snapshots (link, taken_at_ms);
