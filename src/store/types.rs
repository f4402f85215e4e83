//! The rows the store writes and reads.
//!
//! Inputs are plain structs the server fills on its hot path ([`TripStart`], [`TripEnd`],
//! [`DecisionRow`], [`PolicyVersion`], [`RoadSnapshotRow`]); results are what the REST API
//! serves ([`Trip`], [`Decision`], [`LoadedPolicy`], [`RoadSnapshot`], one [`Page`] at a time).
//! Times are milliseconds since the Unix epoch (UTC); durations are seconds. An estimate that is
//! not finite (NaN, infinity) is stored as NULL and reads back as `None`.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A vehicle attached: the start of a trip (one per session).
#[derive(Clone, Debug, PartialEq)]
pub struct TripStart {
    pub session_id: String,
    pub vehicle_id: String,
    pub origin: String,
    pub destination: String,
    pub attached_at_ms: i64,
    /// SHA-256 (hex) of the session's token, so that its vehicle can resume the trip after a
    /// restart (never the token; never served by the REST API).
    pub token_sha256: Option<String>,
}

/// A vehicle's session moving between cells of a city (docs/CLUSTER.md "Handover").
#[derive(Clone, Debug, PartialEq)]
pub enum HandoverRow {
    /// The target took the vehicle: this (the source) cell's segment of the trip ended.
    Out {
        session_id: String,
        vehicle_id: String,
        to_cell: u32,
        left_at_ms: i64,
        hops: u32,
    },
    /// This cell took the vehicle over: the trip's row now names it (written whole if this
    /// cell's database has no row of the trip: cells need not share one). `dead_cell`: it
    /// re-homed from that cell, which died, at that time (ms): this cell writes the dead
    /// one's segment.
    In {
        trip: TripStart,
        hops: u32,
        dead_cell: Option<(u32, i64)>,
    },
}

/// A trip still open in the database: what a restarted server may let its vehicle resume.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenTrip {
    pub session_id: String,
    pub vehicle_id: String,
    pub origin: String,
    pub destination: String,
    pub attached_at_ms: i64,
    pub hops: u32,
    pub token_sha256: String,
}

/// How a trip ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TripOutcome {
    /// The vehicle reached its destination.
    Arrived,
    /// The vehicle detached before arriving.
    Detached,
    /// The server detached it after it fell silent.
    Silent,
    /// The server shut down while it was attached.
    Shutdown,
    /// The server stopped without recording the trip's end (a crash, or a shutdown that could
    /// not record it): closed by the reconciliation at the next start, at the trip's last
    /// recorded sign of life; or a trip whose start could not be committed in time
    /// (`--durability commit`), taken back.
    Interrupted,
}

impl TripOutcome {
    pub const ALL: [TripOutcome; 5] = [
        TripOutcome::Arrived,
        TripOutcome::Detached,
        TripOutcome::Silent,
        TripOutcome::Shutdown,
        TripOutcome::Interrupted,
    ];

    /// The value stored in `trips.outcome`.
    pub fn as_str(self) -> &'static str {
        match self {
            TripOutcome::Arrived => "arrived",
            TripOutcome::Detached => "detached",
            TripOutcome::Silent => "silent",
            TripOutcome::Shutdown => "shutdown",
            TripOutcome::Interrupted => "interrupted",
        }
    }
}

impl fmt::Display for TripOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TripOutcome {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        TripOutcome::ALL
            .into_iter()
            .find(|o| o.as_str() == s)
            .ok_or_else(|| {
                format!(
                    "unknown trip outcome {s:?} (expected arrived, detached, silent, shutdown or interrupted)"
                )
            })
    }
}

/// The end of a trip. The first end of a session wins; a later one is ignored.
#[derive(Clone, Debug, PartialEq)]
pub struct TripEnd {
    pub session_id: String,
    pub ended_at_ms: i64,
    pub outcome: TripOutcome,
    /// The realised travel time (arrived trips).
    pub travel_time_s: Option<f64>,
    /// Next hops the vehicle was given.
    pub hops: u32,
}

/// One next-hop answer.
#[derive(Clone, Debug, PartialEq)]
pub struct DecisionRow {
    pub session_id: String,
    pub vehicle_id: String,
    pub slot: u64,
    pub decided_at_ms: i64,
    /// The intersection the vehicle asked at.
    pub intersection: String,
    /// The link it was sent along.
    pub link: String,
    /// The BS's estimated travel time T̂ of that link.
    pub estimated_link_s: f64,
    /// The estimated travel time from the far end of the link to the destination.
    pub estimated_remaining_s: f64,
    /// The standard deviation of the link estimate (AoI-driven).
    pub uncertainty_s: f64,
    /// The policy that decided.
    pub policy: String,
    /// Time to decide, in microseconds.
    pub latency_us: u64,
    /// Whether the fallback policy answered instead of the configured one.
    pub fallback: bool,
}

/// A policy the server loaded.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyVersion {
    pub name: String,
    pub algorithm: String,
    /// SHA-256 of the policy file, hex (none for an analytic policy).
    pub file_sha256: Option<String>,
    pub loaded_at_ms: i64,
}

/// One link's estimates in a periodic road snapshot.
#[derive(Clone, Debug, PartialEq)]
pub struct RoadSnapshotRow {
    pub taken_at_ms: i64,
    pub slot: u64,
    pub link: String,
    /// Estimated flow F̂ (vehicles the BS places on the link).
    pub flow: f64,
    /// Capacity Ĉ.
    pub capacity: f64,
    /// Estimated travel time T̂.
    pub travel_time_s: f64,
    /// The link's AoI as the BS sees it, in slots.
    pub aoi_slots: f64,
}

/// A trip as stored.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Trip {
    pub id: i64,
    pub session_id: String,
    pub vehicle_id: String,
    pub origin: String,
    pub destination: String,
    pub attached_at_ms: i64,
    /// `None` while the trip is under way.
    pub ended_at_ms: Option<i64>,
    pub outcome: Option<TripOutcome>,
    pub travel_time_s: Option<f64>,
    pub hops: u32,
}

/// A route decision as stored.
#[derive(Clone, Debug, PartialEq, Serialize, sqlx::FromRow)]
pub struct Decision {
    pub id: i64,
    pub session_id: String,
    pub vehicle_id: String,
    #[sqlx(try_from = "i64")]
    pub slot: u64,
    pub decided_at_ms: i64,
    pub intersection: String,
    pub link: String,
    pub estimated_link_s: Option<f64>,
    pub estimated_remaining_s: Option<f64>,
    pub uncertainty_s: Option<f64>,
    pub policy: String,
    #[sqlx(try_from = "i64")]
    pub latency_us: u64,
    pub fallback: bool,
}

/// A policy version as stored.
#[derive(Clone, Debug, PartialEq, Serialize, sqlx::FromRow)]
pub struct LoadedPolicy {
    pub id: i64,
    pub name: String,
    pub algorithm: String,
    pub file_sha256: Option<String>,
    pub loaded_at_ms: i64,
    /// `None` while it is loaded.
    pub unloaded_at_ms: Option<i64>,
}

/// One link of a road snapshot as stored.
#[derive(Clone, Debug, PartialEq, Serialize, sqlx::FromRow)]
pub struct RoadSnapshot {
    pub id: i64,
    pub taken_at_ms: i64,
    #[sqlx(try_from = "i64")]
    pub slot: u64,
    pub link: String,
    pub flow: f64,
    pub capacity: f64,
    pub travel_time_s: Option<f64>,
    pub aoi_slots: f64,
}

/// One page of a listing, newest first.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Page<T> {
    pub items: Vec<T>,
    /// Pass as `page_token` for the next page; `None` on the last page.
    pub next_page_token: Option<String>,
}

/// Filters and paging of a listing (trips, decisions): `since_ms` inclusive, `until_ms`
/// exclusive, on the row's own time (`attached_at_ms`, `decided_at_ms`). `page_size` 0 means
/// [`crate::store::DEFAULT_PAGE_SIZE`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ListQuery {
    pub vehicle_id: Option<String>,
    pub since_ms: Option<i64>,
    pub until_ms: Option<i64>,
    pub page_size: u32,
    pub page_token: Option<String>,
}

/// The query of [`crate::store::Store::trips`] (times filter `attached_at_ms`).
pub type TripQuery = ListQuery;
/// The query of [`crate::store::Store::decisions`] (times filter `decided_at_ms`).
pub type DecisionQuery = ListQuery;

/// Rows per table.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    pub trips: u64,
    /// Trips that have not ended.
    pub open_trips: u64,
    pub decisions: u64,
    pub policy_versions: u64,
    pub road_snapshot_rows: u64,
}
