//! The REST API under `/api/v1` (axum): summary, network, roads, vehicles, trips, decisions,
//! the policy (read and swap), the event stream, and the OpenAPI document.
//!
//! Every error is an RFC 9457 problem (`application/problem+json`: `type`, `title`, `status`,
//! `detail`, and `field` naming the offending parameter when there is one). Query strings are
//! parsed strictly ([`super::query`]). Live reads go through the cell's read-only queries
//! ([`super::views`]), which hold the cell mutex only briefly and never across an `.await`;
//! trips and decisions come from the database. Internal errors are logged and answered with a generic 500.

use super::problem::{json, ApiResult, Kind, Problem};
use super::query::{history_query, parse_vehicle_token, path_param, vehicle_token, Query};
use super::state::AppState;
use super::views::{
    NetworkView, PolicyView, RoadList, RoadView, Summary, VehiclePage, VehicleView,
};
use crate::server::admin_auth::{retry_after_secs, Api, Refusal};
use crate::server::cell::policy_swap::SwapError;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::extract::{ConnectInfo, FromRequestParts, Path, RawQuery, State};
use axum::http::request::Parts;
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::net::SocketAddr;
use utoipa::ToSchema;

/// Largest `PUT /api/v1/policy` body.
pub const MAX_POLICY_BODY: usize = 16 * 1024;

#[utoipa::path(
    get,
    path = "/api/v1/summary",
    tag = "cell",
    summary = "The cell at a glance",
    description = "Fleet size, mean AoI against the bound (V/N − 1)/2, RB utilisation, mean \
        estimated link travel time and F̂/Ĉ, observed trips (mean estimated and realised travel \
        times), counters, and the policy in use.",
    responses(
        (status = 200, description = "The summary", body = Summary),
        (status = 400, description = "A query parameter was given", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn summary(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    Ok(json(&app.cell.summary_view()?))
}

#[utoipa::path(
    get,
    path = "/api/v1/network",
    tag = "cell",
    summary = "The road network",
    description = "Intersections with coordinates, directed links, the bounding box and where \
        the base station is drawn: what the dashboard draws its map from.",
    responses(
        (status = 200, description = "The network", body = NetworkView),
        (status = 400, description = "A query parameter was given", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn network(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    Ok(json(&app.cell.network_view()))
}

#[utoipa::path(
    get,
    path = "/api/v1/roads",
    tag = "cell",
    summary = "Every link as the BS sees it",
    description = "Per directed link: F̂, Ĉ, T̂ and its standard deviation, F̂/Ĉ and the link \
        AoI, from the BS's live estimates. The true state is never known to the server: \
        `true_flow` and `true_travel_time_s` are always null.",
    responses(
        (status = 200, description = "All links, by id", body = RoadList),
        (status = 400, description = "A query parameter was given", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn roads(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    Ok(json(&app.cell.roads_view()?))
}

#[utoipa::path(
    get,
    path = "/api/v1/roads/{id}",
    tag = "cell",
    summary = "One link as the BS sees it",
    params(("id" = String, Path, description = "`FROM->TO` (intersection names, `>` may be percent-encoded as %3E) or the link index")),
    responses(
        (status = 200, description = "The link", body = RoadView),
        (status = 404, description = "No such link", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn road(
    State(app): State<AppState>,
    id: Result<Path<String>, PathRejection>,
    RawQuery(q): RawQuery,
) -> ApiResult {
    let id = path_param(id)?;
    Query::parse(q.as_deref(), &[])?;
    let link = crate::api::convert::link(app.cell.network(), "id", &id).map_err(|e| {
        Problem::new(Kind::NotFound, format!("no link {id:?}: {}", e.reason)).with_field("id")
    })?;
    Ok(json(&app.cell.road_view(link)?))
}

#[utoipa::path(
    get,
    path = "/api/v1/vehicles",
    tag = "cell",
    summary = "Attached vehicles, paged by id",
    description = "Ordered by vehicle id. Follow `next_page_token` until it is null to see every \
        vehicle attached throughout exactly once; vehicles attached or detached meanwhile may \
        or may not appear.",
    params(
        ("page_size" = Option<usize>, Query, description = "1 to 1000 (default 100)", minimum = 1, maximum = 1000),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
    ),
    responses(
        (status = 200, description = "A page of vehicles", body = VehiclePage),
        (status = 400, description = "Bad `page_size` or `page_token`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn vehicles(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    let q = Query::parse(q.as_deref(), &["page_size", "page_token"])?;
    let size = q.page_size()?;
    let after = q.get("page_token").map(parse_vehicle_token).transpose()?;
    let (vehicles, more, total) = app.cell.vehicles_page(after.as_deref(), size)?;
    let next_page_token = if more {
        vehicles.last().map(|v| vehicle_token(&v.id))
    } else {
        None
    };
    Ok(json(&VehiclePage {
        vehicles,
        next_page_token,
        total,
    }))
}

#[utoipa::path(
    get,
    path = "/api/v1/vehicles/{id}",
    tag = "cell",
    summary = "One attached vehicle",
    params(("id" = String, Path, description = "The vehicle id it attached with")),
    responses(
        (status = 200, description = "The vehicle", body = VehicleView),
        (status = 404, description = "Not attached", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn vehicle(
    State(app): State<AppState>,
    id: Result<Path<String>, PathRejection>,
    RawQuery(q): RawQuery,
) -> ApiResult {
    let id = path_param(id)?;
    Query::parse(q.as_deref(), &[])?;
    match app.cell.vehicle_view(&id)? {
        Some(v) => Ok(json(&v)),
        None => Err(
            Problem::new(Kind::NotFound, format!("vehicle {id:?} is not attached"))
                .with_field("id"),
        ),
    }
}

#[utoipa::path(
    get,
    path = "/api/v1/trips",
    tag = "history",
    summary = "Trips, from the database",
    description = "Newest first. Filters combine; `since_ms` (inclusive) and `until_ms` \
        (exclusive) bound the attach time, in ms since the Unix epoch.",
    params(
        ("vehicle_id" = Option<String>, Query, description = "Only this vehicle's trips"),
        ("since_ms" = Option<i64>, Query, description = "Attached at or after (ms since the epoch)"),
        ("until_ms" = Option<i64>, Query, description = "Attached before (ms since the epoch)"),
        ("page_size" = Option<usize>, Query, description = "1 to 1000 (default 100)", minimum = 1, maximum = 1000),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
    ),
    responses(
        (status = 200, description = "A page of trips", body = super::history::TripPage),
        (status = 400, description = "A bad filter or page parameter", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "No database configured, or it is unreachable", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn trips(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    let q = history_query(q.as_deref())?;
    Ok(json(&super::history::trips(&app, &q).await?))
}

#[utoipa::path(
    get,
    path = "/api/v1/decisions",
    tag = "history",
    summary = "Route decisions, from the database",
    description = "Newest first. Filters combine; `since_ms` (inclusive) and `until_ms` \
        (exclusive) bound the decision time, in ms since the Unix epoch.",
    params(
        ("vehicle_id" = Option<String>, Query, description = "Only this vehicle's decisions"),
        ("since_ms" = Option<i64>, Query, description = "Decided at or after (ms since the epoch)"),
        ("until_ms" = Option<i64>, Query, description = "Decided before (ms since the epoch)"),
        ("page_size" = Option<usize>, Query, description = "1 to 1000 (default 100)", minimum = 1, maximum = 1000),
        ("page_token" = Option<String>, Query, description = "`next_page_token` of the previous page"),
    ),
    responses(
        (status = 200, description = "A page of decisions", body = super::history::DecisionPage),
        (status = 400, description = "A bad filter or page parameter", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "No database configured, or it is unreachable", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn decisions(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    let q = history_query(q.as_deref())?;
    Ok(json(&super::history::decisions(&app, &q).await?))
}

#[utoipa::path(
    get,
    path = "/api/v1/policy",
    tag = "policy",
    summary = "The policy in use",
    responses(
        (status = 200, description = "The next-hop policy and the scheduler", body = PolicyView),
    )
)]
pub(crate) async fn get_policy(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    Ok(json(&app.cell.policy_view()))
}

/// The body of `PUT /api/v1/policy`.
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PolicySwap {
    /// An analytic router name (`shortest-free-flow`, `travel-time`, `aoi-aware`), which also
    /// becomes the fallback, or the path of a per-vehicle policy file on the server.
    #[schema(example = "travel-time")]
    pub policy: String,
}

#[utoipa::path(
    put,
    path = "/api/v1/policy",
    tag = "policy",
    summary = "Swap the next-hop policy",
    description = "Authorised by `Authorization: Bearer <AGDRP_ADMIN_TOKEN>`, like the gRPC \
        admin call; a peer whose admin calls keep failing is refused for a while (429, \
        `Retry-After`). A policy file must be a regular file under the server's policy \
        directory (`--policy-dir`) of at most `--policy-max-bytes`. It is fully loaded before it \
        replaces the old policy; requests in flight finish on the old one. A refused swap \
        changes nothing.",
    request_body(content = PolicySwap, content_type = "application/json"),
    security(("admin_token" = [])),
    responses(
        (status = 200, description = "The policy now in use", body = PolicyView),
        (status = 400, description = "Bad body, or a policy that cannot be loaded (no policy directory, outside it, not a regular file, too large, not a policy)", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or wrong bearer token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "The server was started without AGDRP_ADMIN_TOKEN", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over 16 KiB", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many failed admin calls from this address; `Retry-After` says when to try again", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Shutting down", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn put_policy(
    State(app): State<AppState>,
    Peer(peer): Peer,
    headers: HeaderMap,
    RawQuery(q): RawQuery,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let auth = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    if let Err(r) = app.admin.admit(Api::Rest, "PUT /api/v1/policy", peer, auth) {
        return refused(r);
    }
    swap(&app, &headers, q.as_deref(), body)
        .await
        .into_response()
}

/// The answer to a refused admin call.
fn refused(r: Refusal) -> Response {
    match r {
        Refusal::Disabled => Problem::new(Kind::AdminDisabled, r.to_string()).into_response(),
        Refusal::Missing | Refusal::Wrong => Problem::new(Kind::Unauthorized, r.to_string())
            .with_field("Authorization")
            .into_response(),
        Refusal::Throttled { retry_after } => {
            let mut resp = Problem::new(Kind::TooManyRequests, r.to_string()).into_response();
            resp.headers_mut().insert(
                header::RETRY_AFTER,
                HeaderValue::from(retry_after_secs(retry_after)),
            );
            resp
        }
    }
}

/// An authorised swap: the body checked, then the swap.
async fn swap(
    app: &AppState,
    headers: &HeaderMap,
    q: Option<&str>,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult {
    Query::parse(q, &[])?;
    let body = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Problem::new(
                Kind::PayloadTooLarge,
                format!("the body is over {MAX_POLICY_BODY} bytes"),
            )
        } else {
            Problem::invalid("body", e.body_text())
        }
    })?;
    if let Some(ct) = headers.get(header::CONTENT_TYPE) {
        let ct = ct.to_str().unwrap_or("");
        let essence = ct.split(';').next().unwrap_or("").trim();
        if !essence.eq_ignore_ascii_case("application/json") {
            return Err(Problem::invalid(
                "Content-Type",
                format!("the body must be application/json, got {ct:?}"),
            ));
        }
    }
    let swap: PolicySwap = serde_json::from_slice(&body).map_err(|e| {
        Problem::invalid(
            "policy",
            format!("the body must be {{\"policy\": \"<router or file>\"}}: {e}"),
        )
    })?;
    match app.cell.swap_policy(&swap.policy).await {
        Ok(_) => Ok(json(&app.cell.policy_view())),
        Err(SwapError::Invalid(m)) => Err(Problem::invalid("policy", m)),
        Err(e @ (SwapError::Unavailable | SwapError::StoreBehind)) => {
            Err(Problem::new(Kind::Unavailable, e.to_string()))
        }
    }
}

/// The peer's address: there when the server is served with `super::serve::Serve` (as
/// `crate::server::run_cell` does) or `into_make_service_with_connect_info::<SocketAddr>()`.
pub(crate) struct Peer(pub(crate) Option<SocketAddr>);

impl<S: Send + Sync> FromRequestParts<S> for Peer {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        Ok(Peer(
            parts
                .extensions
                .get::<ConnectInfo<SocketAddr>>()
                .map(|c| c.0),
        ))
    }
}

#[utoipa::path(
    get,
    path = "/api/v1/events",
    tag = "live",
    summary = "Live frames (server-sent events)",
    description = "`text/event-stream`: one `event: frame` about every 250 ms whose `data:` is a \
        `Frame` (JSON), the latest frame first on connect. A slow client skips frames (gaps in \
        `seq`) rather than slowing the server. The stream ends when the server shuts down.",
    responses(
        (status = 200, description = "The event stream; each `data:` is a Frame", body = super::frames::Frame, content_type = "text/event-stream"),
        (status = 429, description = "Too many streams open from this address", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Too many streams open, or shutting down", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn events(
    State(app): State<AppState>,
    Peer(peer): Peer,
    RawQuery(q): RawQuery,
) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    match super::frames::stream(&app.hub, peer.map(|p| p.ip())) {
        Ok(sse) => Ok(sse.into_response()),
        Err(r) => stream_refused(r),
    }
}

/// The answer to a live stream (events, FCD) the caps or a shutdown refused.
pub(super) fn stream_refused(r: super::frames::Refused) -> ApiResult {
    use super::frames::Refused;
    match r {
        Refused::Unavailable => Err(Problem::new(
            Kind::Unavailable,
            "live streams are not available (the server is shutting down)",
        )),
        Refused::TooMany(n) => Err(Problem::new(
            Kind::Unavailable,
            format!("{n} live streams are open; try again later"),
        )),
        Refused::TooManyFromIp(n) => {
            let mut r = Problem::new(
                Kind::TooManyRequests,
                format!("{n} live streams are open from your address; close one first"),
            )
            .into_response();
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("5"));
            Ok(r)
        }
    }
}
