//! Trips and route decisions for `/api/v1/trips` and `/api/v1/decisions`, read from the
//! database ([`crate::store`]).
//!
//! The server's store is not wired to the HTTP side yet: until it is, both endpoints validate
//! their parameters and answer 503 (no database configured).

use super::http::AppState;
use super::rest::{HistoryQuery, Kind, Problem};
use serde::Serialize;
use utoipa::ToSchema;

/// One trip: a vehicle's attachment, from attach to arrival (or detach).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct TripView {
    pub vehicle_id: String,
    pub origin: String,
    pub destination: String,
    /// Attach time (ms since the Unix epoch).
    pub attached_at_ms: i64,
    /// Arrival time, or null while under way (or if it detached elsewhere).
    pub arrived_at_ms: Option<i64>,
    /// Realised travel time (model seconds), once arrived.
    pub realised_travel_time_s: Option<f64>,
    /// Next hops the BS gave on this trip.
    pub hops: u32,
}

/// A page of trips.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct TripPage {
    pub trips: Vec<TripView>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

/// One next-hop decision.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct DecisionView {
    pub vehicle_id: String,
    /// The intersection the vehicle asked at.
    pub intersection: String,
    /// The link chosen, `FROM->TO`.
    pub link: String,
    /// T̂ of the chosen link when decided (s).
    pub estimated_travel_time_s: f64,
    /// One standard deviation of that T̂ (s).
    pub uncertainty_s: f64,
    /// The policy that decided.
    pub policy: String,
    /// Time to decide (ms).
    pub latency_ms: f64,
    /// When (ms since the Unix epoch).
    pub decided_at_ms: i64,
}

/// A page of decisions.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct DecisionPage {
    pub decisions: Vec<DecisionView>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

fn no_store() -> Problem {
    Problem::new(
        Kind::Unavailable,
        "no database is configured for this server (start it with --database)",
    )
}

pub(super) async fn trips(_app: &AppState, _q: &HistoryQuery) -> Result<TripPage, Problem> {
    Err(no_store())
}

pub(super) async fn decisions(_app: &AppState, _q: &HistoryQuery) -> Result<DecisionPage, Problem> {
    Err(no_store())
}
