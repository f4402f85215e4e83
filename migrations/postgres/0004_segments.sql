-- agdrp schema, version 4 (PostgreSQL dialect; migrations/sqlite/0004_segments.sql is the same).
-- Handover between cells of a city (docs/CLUSTER.md): a trip stays one row in `trips`, whose
-- `cell` is the cell serving it now (the target of a handover rewrites it); each cell it was
-- handed over from leaves one row here when the target took the vehicle. So a trip's
-- segments are its rows here, in order, then its final cell in `trips`.

CREATE TABLE trip_segments (
    id          BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    session_id  TEXT    NOT NULL,
    vehicle_id  TEXT    NOT NULL,
    cell        BIGINT  NOT NULL,
    to_cell     BIGINT  NOT NULL,
    left_at_ms  BIGINT  NOT NULL,
    hops        BIGINT  NOT NULL
);
CREATE INDEX trip_segments_session ON trip_segments (session_id, id);
