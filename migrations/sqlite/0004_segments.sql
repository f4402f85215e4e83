-- agdrp schema, version 4 (SQLite dialect; migrations/postgres/0004_segments.sql is the same).
-- Handover between cells of a city (docs/CLUSTER.md): a trip stays one row in `trips`, whose
-- `cell` is the cell serving it now (the target of a handover rewrites it); each cell it was
-- handed over from leaves one row here when the target took the vehicle. So a trip's
-- segments are its rows here, in order, then its final cell in `trips`.

CREATE TABLE trip_segments (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id  TEXT    NOT NULL,
    vehicle_id  TEXT    NOT NULL,
    cell        INTEGER NOT NULL,
    to_cell     INTEGER NOT NULL,
    left_at_ms  INTEGER NOT NULL,
    hops        INTEGER NOT NULL
);
CREATE INDEX trip_segments_session ON trip_segments (session_id, id);
