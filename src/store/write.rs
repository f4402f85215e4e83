//! One batch of [`Write`]s in one transaction ([`Store::apply`]).
//!
//! Rows of a kind go in multi-row `INSERT`s (chunked under both dialects' bind limits): trip
//! starts, then decisions, then snapshot rows; policy loads and unloads follow in the order they
//! were recorded (an unload closes the newest open version of that name); trip ends come last,
//! so a trip started and ended in the same batch is complete. A repeated trip start (same
//! session) is ignored, and so is a second end of a trip: the first one wins.

use super::writer::{KindCounts, Write};
use super::{
    DecisionRow, HandoverRow, PolicyVersion, RoadSnapshotRow, Store, StoreError, TripEnd, TripStart,
};

/// Rows per multi-row insert (× 5, 12 and 8 binds: well under SQLite's 32766 and
/// PostgreSQL's 65535).
const TRIP_CHUNK: usize = 1000;
const DECISION_CHUNK: usize = 500;
const SNAPSHOT_CHUNK: usize = 1000;

/// A non-finite value is stored as NULL (SQLite turns NaN into NULL anyway; JSON has neither).
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// An unsigned count as the signed 64-bit integer both dialects store.
fn int(x: u64) -> i64 {
    i64::try_from(x).unwrap_or(i64::MAX)
}

enum PolicyEvent<'a> {
    Loaded(&'a PolicyVersion),
    Unloaded(&'a str, i64),
}

/// A batch sorted by table.
#[derive(Default)]
struct Plan<'a> {
    starts: Vec<&'a TripStart>,
    ends: Vec<&'a TripEnd>,
    decisions: Vec<&'a DecisionRow>,
    snapshots: Vec<&'a RoadSnapshotRow>,
    policies: Vec<PolicyEvent<'a>>,
    handovers: Vec<&'a HandoverRow>,
}

impl<'a> Plan<'a> {
    fn of(batch: &'a [Write]) -> Self {
        let mut p = Plan::default();
        for w in batch {
            match w {
                Write::TripStarted(t) => p.starts.push(t),
                Write::TripEnded(t) => p.ends.push(t),
                Write::Decision(d) => p.decisions.push(d),
                Write::Snapshot(rows) => p.snapshots.extend(rows),
                Write::Handover(h) => p.handovers.push(h),
                Write::PolicyLoaded(v) => p.policies.push(PolicyEvent::Loaded(v)),
                Write::PolicyUnloaded {
                    name,
                    unloaded_at_ms,
                } => p
                    .policies
                    .push(PolicyEvent::Unloaded(name, *unloaded_at_ms)),
            }
        }
        p
    }
}

const END_TRIP: &str = "UPDATE trips SET ended_at_ms = $2, outcome = $3, travel_time_s = $4, \
     hops = $5 WHERE session_id = $1 AND ended_at_ms IS NULL";
const SEGMENT_ENDED: &str = "INSERT INTO trip_segments (session_id, vehicle_id, cell, to_cell, \
     left_at_ms, hops) VALUES ($1, $2, $3, $4, $5, $6)";
/// The target's row of a handed-over trip: the source's when they share a database (then only
/// the serving cell and the hops change), else the whole trip.
const TRIP_HANDED_IN: &str = "INSERT INTO trips (session_id, vehicle_id, origin, destination, \
     attached_at_ms, token_sha256, cell, hops) VALUES ($1, $2, $3, $4, $5, $6, $7, $8) \
     ON CONFLICT (session_id) DO UPDATE SET cell = excluded.cell, hops = excluded.hops \
     WHERE trips.ended_at_ms IS NULL";
const LOAD_POLICY: &str = "INSERT INTO policy_versions (name, algorithm, file_sha256, \
     loaded_at_ms, cell) VALUES ($1, $2, $3, $4, $5)";
const UNLOAD_POLICY: &str = "UPDATE policy_versions SET unloaded_at_ms = $2 WHERE id = \
     (SELECT MAX(id) FROM policy_versions WHERE name = $1 AND cell = $3 \
      AND unloaded_at_ms IS NULL)";

impl Store {
    /// Writes `batch` in one transaction, all or nothing; returns the rows written, by kind.
    /// Trip ends that matched no open trip are logged (they still count as written).
    pub async fn apply(&self, batch: &[Write]) -> Result<KindCounts, StoreError> {
        let plan = Plan::of(batch);
        let mut counts = KindCounts::default();
        for w in batch {
            counts.add(w.kind(), w.rows());
        }
        let cell = self.cell;
        let unmatched: u64 = with_pool!(self, pool => async {
            let mut conn = pool.acquire().await?;
            let written = async {
            let mut tx = sqlx::Connection::begin(&mut *conn).await?;
            for chunk in plan.starts.chunks(TRIP_CHUNK) {
                let mut b = sqlx::QueryBuilder::new(
                    "INSERT INTO trips (session_id, vehicle_id, origin, destination, \
                     attached_at_ms, token_sha256, cell) ",
                );
                b.push_values(chunk, |mut row, t| {
                    row.push_bind(t.session_id.as_str())
                        .push_bind(t.vehicle_id.as_str())
                        .push_bind(t.origin.as_str())
                        .push_bind(t.destination.as_str())
                        .push_bind(t.attached_at_ms)
                        .push_bind(t.token_sha256.as_deref())
                        .push_bind(cell);
                });
                b.push(" ON CONFLICT (session_id) DO NOTHING");
                b.build().execute(&mut *tx).await?;
            }
            for chunk in plan.decisions.chunks(DECISION_CHUNK) {
                let mut b = sqlx::QueryBuilder::new(
                    "INSERT INTO route_decisions (session_id, vehicle_id, slot, decided_at_ms, \
                     intersection, link, estimated_link_s, estimated_remaining_s, \
                     uncertainty_s, policy, latency_us, fallback) ",
                );
                b.push_values(chunk, |mut row, d| {
                    row.push_bind(d.session_id.as_str())
                        .push_bind(d.vehicle_id.as_str())
                        .push_bind(int(d.slot))
                        .push_bind(d.decided_at_ms)
                        .push_bind(d.intersection.as_str())
                        .push_bind(d.link.as_str())
                        .push_bind(finite(d.estimated_link_s))
                        .push_bind(finite(d.estimated_remaining_s))
                        .push_bind(finite(d.uncertainty_s))
                        .push_bind(d.policy.as_str())
                        .push_bind(int(d.latency_us))
                        .push_bind(d.fallback);
                });
                b.build().execute(&mut *tx).await?;
            }
            for chunk in plan.snapshots.chunks(SNAPSHOT_CHUNK) {
                let mut b = sqlx::QueryBuilder::new(
                    "INSERT INTO road_snapshots (taken_at_ms, slot, link, flow, capacity, \
                     travel_time_s, aoi_slots, cell) ",
                );
                b.push_values(chunk, |mut row, s| {
                    row.push_bind(s.taken_at_ms)
                        .push_bind(int(s.slot))
                        .push_bind(s.link.as_str())
                        .push_bind(s.flow)
                        .push_bind(s.capacity)
                        .push_bind(finite(s.travel_time_s))
                        .push_bind(s.aoi_slots)
                        .push_bind(cell);
                });
                b.build().execute(&mut *tx).await?;
            }
            for event in &plan.policies {
                match event {
                    PolicyEvent::Loaded(v) => {
                        sqlx::query(LOAD_POLICY)
                            .bind(v.name.as_str())
                            .bind(v.algorithm.as_str())
                            .bind(v.file_sha256.as_deref())
                            .bind(v.loaded_at_ms)
                            .bind(cell)
                            .execute(&mut *tx)
                            .await?;
                    }
                    PolicyEvent::Unloaded(name, at) => {
                        sqlx::query(UNLOAD_POLICY)
                            .bind(*name)
                            .bind(*at)
                            .bind(cell)
                            .execute(&mut *tx)
                            .await?;
                    }
                }
            }
            // Handovers before the ends: a trip handed in and ended in one batch has its row.
            for h in &plan.handovers {
                match h {
                    HandoverRow::Out {
                        session_id,
                        vehicle_id,
                        to_cell,
                        left_at_ms,
                        hops,
                    } => {
                        sqlx::query(SEGMENT_ENDED)
                            .bind(session_id.as_str())
                            .bind(vehicle_id.as_str())
                            .bind(cell)
                            .bind(i64::from(*to_cell))
                            .bind(*left_at_ms)
                            .bind(i64::from(*hops))
                            .execute(&mut *tx)
                            .await?;
                    }
                    HandoverRow::In {
                        trip: t,
                        hops,
                        dead_cell,
                    } => {
                        if let Some((dead, at)) = dead_cell {
                            sqlx::query(SEGMENT_ENDED)
                                .bind(t.session_id.as_str())
                                .bind(t.vehicle_id.as_str())
                                .bind(i64::from(*dead))
                                .bind(cell)
                                .bind(*at)
                                .bind(i64::from(*hops))
                                .execute(&mut *tx)
                                .await?;
                        }
                        sqlx::query(TRIP_HANDED_IN)
                            .bind(t.session_id.as_str())
                            .bind(t.vehicle_id.as_str())
                            .bind(t.origin.as_str())
                            .bind(t.destination.as_str())
                            .bind(t.attached_at_ms)
                            .bind(t.token_sha256.as_deref())
                            .bind(cell)
                            .bind(i64::from(*hops))
                            .execute(&mut *tx)
                            .await?;
                    }
                }
            }
            let mut unmatched = 0u64;
            for t in &plan.ends {
                let r = sqlx::query(END_TRIP)
                    .bind(t.session_id.as_str())
                    .bind(t.ended_at_ms)
                    .bind(t.outcome.as_str())
                    .bind(t.travel_time_s.and_then(finite))
                    .bind(i64::from(t.hops))
                    .execute(&mut *tx)
                    .await?;
                if r.rows_affected() == 0 {
                    unmatched += 1;
                    tracing::warn!(
                        session_id = %t.session_id,
                        "trip end matches no open trip (never started, or already ended); ignored"
                    );
                }
            }
            tx.commit().await?;
            Ok::<u64, sqlx::Error>(unmatched)
            }
            .await;
            if written.is_err() {
                // A transaction that failed (SQLITE_FULL on a full disk, a commit cut off) can
                // leave its connection inside it, holding the write lock, until the rollback
                // sqlx queues runs on the connection's next use: every other connection then
                // waits out the busy timeout. Close it instead of giving it back.
                let _ = conn.close().await;
            }
            written
        }
        .await)
        .map_err(|e| self.err(e))?;
        if unmatched > 0 {
            tracing::debug!(unmatched, "trip ends without an open trip in this batch");
        }
        Ok(counts)
    }
}
