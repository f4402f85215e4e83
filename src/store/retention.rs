//! Retention: rows older than a per-table age are deleted, in small chunks, off the hot path.
//!
//! A cell writes about 13 M road-snapshot rows a day on `city-20x20`; nothing else would ever
//! delete them. [`Store::prune`] deletes, per table, the rows older than its age
//! ([`Retention`]; `None` keeps the table for ever) in chunks of [`Retention::chunk`] rows, one
//! short transaction each, so that the writer's batches interleave with it instead of waiting
//! behind one long delete. Trips are kept unless asked (`--retain-trips-days`), and only ended
//! trips are ever deleted; a policy version only once unloaded. The server runs it from its
//! own task every [`Retention::interval`] (`crate::server::persist::retention`).

use super::{Store, StoreError};
use serde::Serialize;
use std::time::Duration;

/// How long each table's rows are kept.
#[derive(Clone, Debug, PartialEq)]
pub struct Retention {
    /// Route decisions, by `decided_at_ms` (default 30 days).
    pub decisions: Option<Duration>,
    /// Road snapshot rows, by `taken_at_ms` (default 7 days).
    pub snapshots: Option<Duration>,
    /// Ended trips, by `attached_at_ms` (default: kept).
    pub trips: Option<Duration>,
    /// Unloaded policy versions, by `unloaded_at_ms` (default: kept).
    pub policy_versions: Option<Duration>,
    /// Between two passes.
    pub interval: Duration,
    /// Rows per delete statement.
    pub chunk: u32,
}

const DAY: Duration = Duration::from_secs(86_400);

impl Default for Retention {
    fn default() -> Self {
        Retention {
            decisions: Some(30 * DAY),
            snapshots: Some(7 * DAY),
            trips: None,
            policy_versions: None,
            interval: Duration::from_secs(3600),
            chunk: 10_000,
        }
    }
}

impl Retention {
    /// Whether any table is pruned at all.
    pub fn is_off(&self) -> bool {
        self.decisions.is_none()
            && self.snapshots.is_none()
            && self.trips.is_none()
            && self.policy_versions.is_none()
    }
}

/// Rows a pass deleted, by table.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Pruned {
    pub route_decisions: u64,
    pub road_snapshots: u64,
    pub trips: u64,
    /// Segments of handed-over trips (a city), pruned with the trips, by `left_at_ms`.
    pub trip_segments: u64,
    pub policy_versions: u64,
}

impl Pruned {
    pub fn total(&self) -> u64 {
        self.route_decisions
            + self.road_snapshots
            + self.trips
            + self.trip_segments
            + self.policy_versions
    }
}

/// One chunked delete: the rows of `table` matching `old` (with `$1` the cutoff in ms).
struct Rule {
    table: &'static str,
    old: &'static str,
}

const DECISIONS: Rule = Rule {
    table: "route_decisions",
    old: "decided_at_ms < $1",
};
const SNAPSHOTS: Rule = Rule {
    table: "road_snapshots",
    old: "taken_at_ms < $1",
};
const TRIPS: Rule = Rule {
    table: "trips",
    old: "attached_at_ms < $1 AND ended_at_ms IS NOT NULL",
};
const SEGMENTS: Rule = Rule {
    table: "trip_segments",
    old: "left_at_ms < $1",
};
const POLICIES: Rule = Rule {
    table: "policy_versions",
    old: "unloaded_at_ms IS NOT NULL AND unloaded_at_ms < $1",
};

/// The cutoff (ms since the epoch) for rows older than `age` at `now_ms`.
fn cutoff(now_ms: i64, age: Duration) -> i64 {
    now_ms.saturating_sub(i64::try_from(age.as_millis()).unwrap_or(i64::MAX))
}

impl Store {
    /// Deletes what `r` says is too old at `now_ms`, chunk by chunk; returns the rows deleted.
    pub async fn prune(&self, r: &Retention, now_ms: i64) -> Result<Pruned, StoreError> {
        let mut p = Pruned::default();
        let chunk = r.chunk.max(1);
        if let Some(age) = r.decisions {
            p.route_decisions = self
                .prune_table(&DECISIONS, cutoff(now_ms, age), chunk)
                .await?;
        }
        if let Some(age) = r.snapshots {
            p.road_snapshots = self
                .prune_table(&SNAPSHOTS, cutoff(now_ms, age), chunk)
                .await?;
        }
        if let Some(age) = r.trips {
            p.trips = self.prune_table(&TRIPS, cutoff(now_ms, age), chunk).await?;
            p.trip_segments = self
                .prune_table(&SEGMENTS, cutoff(now_ms, age), chunk)
                .await?;
        }
        if let Some(age) = r.policy_versions {
            p.policy_versions = self
                .prune_table(&POLICIES, cutoff(now_ms, age), chunk)
                .await?;
        }
        Ok(p)
    }

    async fn prune_table(&self, rule: &Rule, before: i64, chunk: u32) -> Result<u64, StoreError> {
        let sql = format!(
            "DELETE FROM {t} WHERE id IN (SELECT id FROM {t} WHERE {old} ORDER BY id LIMIT $2)",
            t = rule.table,
            old = rule.old
        );
        let mut deleted = 0;
        loop {
            let n = with_pool!(self, pool => sqlx::query(&sql)
                .bind(before)
                .bind(i64::from(chunk))
                .execute(pool)
                .await
                .map(|r| r.rows_affected()))
            .map_err(|e| self.err(e))?;
            deleted += n;
            if n < u64::from(chunk) {
                return Ok(deleted);
            }
            // Let the writer's batches in between two chunks.
            tokio::task::yield_now().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cutoff_is_the_age_before_now_and_never_overflows() {
        assert_eq!(cutoff(10_000, Duration::from_secs(3)), 7_000);
        assert_eq!(cutoff(0, Duration::MAX), -i64::MAX);
    }

    #[test]
    fn by_default_trips_and_policy_versions_are_kept() {
        let r = Retention::default();
        assert_eq!(r.trips, None);
        assert_eq!(r.policy_versions, None);
        assert!(r.decisions.is_some() && r.snapshots.is_some() && !r.is_off());
    }
}
