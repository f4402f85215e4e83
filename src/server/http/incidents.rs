//! `GET /api/v1/incidents`: the roads the cell's estimates say have slowed, since when, and
//! the last that cleared (issue #27 §5; the record is the cell's, `server::cell::watch`).

use super::problem::{json, ApiResult, Problem};
use super::query::Query;
use super::state::AppState;
use crate::api::convert::link_name;
use crate::model::watch::{CLEAR_AFTER_S, CLEAR_FACTOR, SLOW_FACTOR};
use crate::model::Network;
use crate::server::cell::watch::{ClearedRoad, IncidentsNow, SlowedRoad};
use axum::extract::{RawQuery, State};
use serde::Serialize;
use utoipa::ToSchema;

/// A road slowed now.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct SlowedRoadView {
    /// Road index (`/api/v1/network`'s links name their road).
    pub road: u32,
    #[schema(example = "r1c1-r1c2")]
    pub name: String,
    /// Its links, `FROM->TO`: two for a two-way road, one for a one-way road.
    pub links: Vec<String>,
    pub since_slot: u64,
    /// When the BS first saw it slowed (ms since the Unix epoch).
    pub since_ms: i64,
    /// Seconds it has been slowed (wall clock).
    pub for_s: f64,
    /// Slots it has been slowed (model time: `for_slots · slot_ms`, whatever the time scale).
    pub for_slots: u64,
    /// T̂ / free flow of its slower link now.
    pub factor: f64,
}

/// A slowed road that has cleared.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct ClearedRoadView {
    pub road: u32,
    pub name: String,
    pub since_slot: u64,
    pub since_ms: i64,
    /// The first slot of the hold under the clear factor (its estimate was back then) …
    pub cleared_slot: u64,
    /// … and when the hold ended and it was declared clear.
    pub cleared_ms: i64,
    /// Seconds it was slowed (wall clock).
    pub lasted_s: f64,
    /// Slots it was slowed (model time).
    pub lasted_slots: u64,
}

/// `GET /api/v1/incidents`.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct IncidentsView {
    pub slot: u64,
    /// A road slows when T̂ of a link reaches this × free flow …
    pub slow_factor: f64,
    /// … and clears when both have stayed under this …
    pub clear_factor: f64,
    /// … for this many seconds.
    pub clear_after_s: f64,
    /// The roads slowed now, by road index.
    pub slowed: Vec<SlowedRoadView>,
    /// The last cleared (at most 32), newest first.
    pub recent: Vec<ClearedRoadView>,
}

fn slowed(net: &Network, s: &SlowedRoad, slot: u64, now_ms: i64) -> SlowedRoadView {
    let r = s.road;
    SlowedRoadView {
        road: r.0,
        name: net.road_name(r).to_owned(),
        links: net
            .road_links(r)
            .iter()
            .map(|&l| link_name(net, l))
            .collect(),
        since_slot: s.since_slot,
        since_ms: s.since_ms,
        for_s: (now_ms - s.since_ms).max(0) as f64 / 1000.0,
        for_slots: slot.saturating_sub(s.since_slot),
        factor: (s.factor * 1000.0).round() / 1000.0,
    }
}

fn cleared(net: &Network, c: &ClearedRoad) -> ClearedRoadView {
    ClearedRoadView {
        road: c.road.0,
        name: net.road_name(c.road).to_owned(),
        since_slot: c.since_slot,
        since_ms: c.since_ms,
        cleared_slot: c.slot,
        cleared_ms: c.at_ms,
        lasted_s: (c.at_ms - c.since_ms).max(0) as f64 / 1000.0,
        lasted_slots: c.slot.saturating_sub(c.since_slot),
    }
}

/// The view of `now` on `net`.
pub fn view(net: &Network, now: &IncidentsNow, now_ms: i64) -> IncidentsView {
    IncidentsView {
        slot: now.slot,
        slow_factor: SLOW_FACTOR,
        clear_factor: CLEAR_FACTOR,
        clear_after_s: CLEAR_AFTER_S,
        slowed: now
            .slowed
            .iter()
            .map(|s| slowed(net, s, now.slot, now_ms))
            .collect(),
        recent: now.recent.iter().map(|c| cleared(net, c)).collect(),
    }
}

#[utoipa::path(
    get,
    path = "/api/v1/incidents",
    tag = "cell",
    summary = "Roads the BS believes slowed",
    description = "The incidents the base station has seen: every road whose estimated travel \
        time T̂ reached 2× free flow on one of its links and has not yet stayed under 1.5× on both \
        for 5 s, \
        with since when, and the last 32 that cleared. The server knows no truth: a road shows \
        here once the vehicles on it have reported it slow (with the probe estimator, \
        `traffic.probe_half_life_s`; BPR on stale flows rarely gets there).",
    responses(
        (status = 200, description = "Slowed and recently cleared roads", body = IncidentsView),
        (status = 400, description = "A query parameter was given", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn incidents(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    let now = app.cell.incidents()?;
    Ok(json(&view(app.cell.network(), &now, crate::api::now_ms())))
}
