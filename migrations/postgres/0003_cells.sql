-- agdrp schema, version 3 (PostgreSQL dialect; migrations/sqlite/0003_cells.sql is the same).
-- A city of cells may share one database (docs/CLUSTER.md): every trip, policy version and road
-- snapshot names the cell that wrote it (0 for a single cell), and a cell's start-up
-- reconciliation closes only its own open rows.

ALTER TABLE trips ADD COLUMN cell INTEGER NOT NULL DEFAULT 0;
ALTER TABLE policy_versions ADD COLUMN cell INTEGER NOT NULL DEFAULT 0;
ALTER TABLE road_snapshots ADD COLUMN cell INTEGER NOT NULL DEFAULT 0;

CREATE INDEX trips_open_cell ON trips (cell, id) WHERE ended_at_ms IS NULL;
