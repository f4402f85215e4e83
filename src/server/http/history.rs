//! Trips and route decisions for `/api/v1/trips` and `/api/v1/decisions`, read from the
//! database through [`crate::store::Store`] (newest first, paged by the store's opaque tokens).
//!
//! A server without a database answers both with a 503 problem. Store errors that name a
//! request parameter (a bad page token, an out-of-range value) are 400s naming it; any other
//! database error is logged and answered with a generic 503 (the detail never reaches the
//! client).

use super::problem::{Kind, Problem};
use super::query::HistoryQuery;
use super::state::AppState;
use crate::store::{Decision, ListQuery, StoreError, Trip};
use serde::Serialize;
use utoipa::ToSchema;

/// One trip: a vehicle's attachment, from attach to arrival (or detach).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct TripView {
    pub id: i64,
    /// The attach's session id.
    pub session_id: String,
    pub vehicle_id: String,
    pub origin: String,
    pub destination: String,
    /// Attach time (ms since the Unix epoch).
    pub attached_at_ms: i64,
    /// When the trip ended; null while under way.
    pub ended_at_ms: Option<i64>,
    /// `arrived`, `detached`, `silent` (detached by the server after silence) or `shutdown`;
    /// null while under way.
    pub outcome: Option<String>,
    /// Realised travel time (s), for an arrival.
    pub travel_time_s: Option<f64>,
    /// Next hops the BS gave on this trip.
    pub hops: u32,
}

/// A page of trips, newest first.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct TripPage {
    pub trips: Vec<TripView>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

/// One next-hop decision.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct DecisionView {
    pub id: i64,
    pub session_id: String,
    pub vehicle_id: String,
    /// The slot it was decided in.
    pub slot: u64,
    /// When (ms since the Unix epoch).
    pub decided_at_ms: i64,
    /// The intersection the vehicle asked at.
    pub intersection: String,
    /// The link chosen, `FROM->TO`.
    pub link: String,
    /// T̂ of the chosen link when decided (s).
    pub estimated_link_s: Option<f64>,
    /// T̂ shortest-path cost of the rest of the route (s).
    pub estimated_remaining_s: Option<f64>,
    /// One standard deviation of the link's T̂ (s).
    pub uncertainty_s: Option<f64>,
    /// The policy that decided.
    pub policy: String,
    /// Time to decide (µs).
    pub latency_us: u64,
    /// True when the learned policy could not answer and its fallback router did.
    pub fallback: bool,
}

/// A page of decisions, newest first.
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct DecisionPage {
    pub decisions: Vec<DecisionView>,
    /// Pass as `page_token` for the next page; null on the last page.
    pub next_page_token: Option<String>,
}

impl From<Trip> for TripView {
    fn from(t: Trip) -> Self {
        TripView {
            id: t.id,
            session_id: t.session_id,
            vehicle_id: t.vehicle_id,
            origin: t.origin,
            destination: t.destination,
            attached_at_ms: t.attached_at_ms,
            ended_at_ms: t.ended_at_ms,
            outcome: t.outcome.map(|o| o.as_str().to_owned()),
            travel_time_s: t.travel_time_s,
            hops: t.hops,
        }
    }
}

impl From<Decision> for DecisionView {
    fn from(d: Decision) -> Self {
        DecisionView {
            id: d.id,
            session_id: d.session_id,
            vehicle_id: d.vehicle_id,
            slot: d.slot,
            decided_at_ms: d.decided_at_ms,
            intersection: d.intersection,
            link: d.link,
            estimated_link_s: d.estimated_link_s,
            estimated_remaining_s: d.estimated_remaining_s,
            uncertainty_s: d.uncertainty_s,
            policy: d.policy,
            latency_us: d.latency_us,
            fallback: d.fallback,
        }
    }
}

fn no_store() -> Problem {
    Problem::new(
        Kind::Unavailable,
        "no database is configured for this server (start it with --database)",
    )
}

fn store_problem(e: StoreError) -> Problem {
    match e {
        StoreError::BadPageToken { .. } => Problem::invalid(
            "page_token",
            "`page_token` is not a token this endpoint gave out",
        ),
        StoreError::InvalidArgument { field, reason } => {
            Problem::invalid(field, format!("`{field}`: {reason}"))
        }
        other => {
            tracing::error!(error = %other, "database read failed");
            Problem::new(
                Kind::Unavailable,
                "the database could not be read; the error is in the server's log",
            )
        }
    }
}

/// The store's form of a validated REST query.
fn list_query(q: &HistoryQuery) -> ListQuery {
    ListQuery {
        vehicle_id: q.vehicle_id.clone(),
        since_ms: q.since_ms,
        until_ms: q.until_ms,
        page_size: q.page_size as u32,
        page_token: q.page_token.clone(),
    }
}

pub(super) async fn trips(app: &AppState, q: &HistoryQuery) -> Result<TripPage, Problem> {
    let store = app.store.as_ref().ok_or_else(no_store)?;
    let page = store.trips(&list_query(q)).await.map_err(store_problem)?;
    Ok(TripPage {
        trips: page.items.into_iter().map(TripView::from).collect(),
        next_page_token: page.next_page_token,
    })
}

pub(super) async fn decisions(app: &AppState, q: &HistoryQuery) -> Result<DecisionPage, Problem> {
    let store = app.store.as_ref().ok_or_else(no_store)?;
    let page = store
        .decisions(&list_query(q))
        .await
        .map_err(store_problem)?;
    Ok(DecisionPage {
        decisions: page.items.into_iter().map(DecisionView::from).collect(),
        next_page_token: page.next_page_token,
    })
}
