//! The REST API under `/api/v1` (axum): summary, network, roads, vehicles, trips, decisions,
//! the policy (read and swap), the event stream, and the OpenAPI document.
//!
//! Every error is an RFC 9457 problem (`application/problem+json`: `type`, `title`, `status`,
//! `detail`, and `field` naming the offending parameter when there is one). Query strings are
//! parsed here, strictly: an unknown parameter, a repeated one, or a value out of range is a
//! 400 naming it. Live reads go through the snapshot functions of [`super::views`], which hold
//! the cell mutex only briefly and never across an `.await`; trips and decisions come from the
//! database. Internal errors are logged and answered with a generic 500.

use super::config::CellError;
use super::http::AppState;
use super::views::{
    NetworkView, PolicyView, RoadList, RoadView, Summary, VehiclePage, VehicleView,
};
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::extract::{Path, RawQuery, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The media type of every error body.
pub const PROBLEM_CONTENT_TYPE: &str = "application/problem+json";
/// Default and largest `page_size`.
pub const DEFAULT_PAGE_SIZE: usize = 100;
pub const MAX_PAGE_SIZE: usize = 1000;
/// Largest `PUT /api/v1/policy` body.
pub const MAX_POLICY_BODY: usize = 16 * 1024;

/// An RFC 9457 problem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A URI naming the kind of problem (`urn:agdrp:problem:…`, listed in docs/REST.md).
    #[serde(rename = "type")]
    #[schema(example = "urn:agdrp:problem:invalid-parameter")]
    pub kind: String,
    /// Short, fixed per kind.
    #[schema(example = "Invalid parameter")]
    pub title: String,
    /// The HTTP status code.
    #[schema(example = 400)]
    pub status: u16,
    /// What was wrong with this request.
    #[schema(example = "`page_size` must be an integer from 1 to 1000, got \"0\"")]
    pub detail: String,
    /// The offending parameter (query, path or body field), when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(example = "page_size")]
    pub field: Option<String>,
}

/// The kinds of problem this API answers with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    InvalidParameter,
    NotFound,
    NoSuchRoute,
    MethodNotAllowed,
    Unauthorized,
    AdminDisabled,
    PayloadTooLarge,
    Unavailable,
    Internal,
}

impl Kind {
    fn parts(self) -> (&'static str, &'static str, StatusCode) {
        use Kind::*;
        match self {
            InvalidParameter => (
                "urn:agdrp:problem:invalid-parameter",
                "Invalid parameter",
                StatusCode::BAD_REQUEST,
            ),
            NotFound => (
                "urn:agdrp:problem:not-found",
                "Not found",
                StatusCode::NOT_FOUND,
            ),
            NoSuchRoute => (
                "urn:agdrp:problem:no-such-route",
                "No such route",
                StatusCode::NOT_FOUND,
            ),
            MethodNotAllowed => (
                "urn:agdrp:problem:method-not-allowed",
                "Method not allowed",
                StatusCode::METHOD_NOT_ALLOWED,
            ),
            Unauthorized => (
                "urn:agdrp:problem:unauthorized",
                "Unauthorized",
                StatusCode::UNAUTHORIZED,
            ),
            AdminDisabled => (
                "urn:agdrp:problem:admin-disabled",
                "Admin API disabled",
                StatusCode::FORBIDDEN,
            ),
            PayloadTooLarge => (
                "urn:agdrp:problem:payload-too-large",
                "Payload too large",
                StatusCode::PAYLOAD_TOO_LARGE,
            ),
            Unavailable => (
                "urn:agdrp:problem:unavailable",
                "Service unavailable",
                StatusCode::SERVICE_UNAVAILABLE,
            ),
            Internal => (
                "urn:agdrp:problem:internal",
                "Internal error",
                StatusCode::INTERNAL_SERVER_ERROR,
            ),
        }
    }
}

impl Problem {
    pub fn new(kind: Kind, detail: impl Into<String>) -> Self {
        let (uri, title, status) = kind.parts();
        Problem {
            kind: uri.to_owned(),
            title: title.to_owned(),
            status: status.as_u16(),
            detail: detail.into(),
            field: None,
        }
    }

    /// A 400 naming `field`.
    pub fn invalid(field: &str, detail: impl Into<String>) -> Self {
        Problem::new(Kind::InvalidParameter, detail).with_field(field)
    }

    pub fn with_field(mut self, field: &str) -> Self {
        self.field = Some(field.to_owned());
        self
    }

    /// A 500 whose detail stays in the log.
    pub fn internal(what: &str, err: &dyn std::fmt::Display) -> Self {
        tracing::error!(error = %err, "{what}");
        Problem::new(
            Kind::Internal,
            "the server could not answer; the error is in its log",
        )
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_string(&self).unwrap_or_else(|_| {
            r#"{"type":"urn:agdrp:problem:internal","title":"Internal error","status":500,"detail":""}"#
                .to_owned()
        });
        let mut r = (
            status,
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static(PROBLEM_CONTENT_TYPE),
            )],
            body,
        )
            .into_response();
        if status == StatusCode::UNAUTHORIZED {
            r.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"agdrp-admin\""),
            );
        }
        r
    }
}

impl From<CellError> for Problem {
    fn from(e: CellError) -> Self {
        match e {
            CellError::InvalidArgument(f) => Problem::invalid(f.field, f.reason),
            CellError::NotFound(id) => {
                Problem::new(Kind::NotFound, format!("vehicle {id:?} is not attached"))
            }
            CellError::Unavailable => {
                Problem::new(Kind::Unavailable, "the server is shutting down")
            }
            other @ (CellError::AlreadyExists(_)
            | CellError::FailedPrecondition(_)
            | CellError::Internal(_)) => Problem::internal("cell read failed", &other),
        }
    }
}

/// A JSON 200.
pub(super) fn json<T: Serialize>(v: &T) -> Response {
    match serde_json::to_string(v) {
        Ok(body) => (
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            )],
            body,
        )
            .into_response(),
        Err(e) => Problem::internal("could not encode a response", &e).into_response(),
    }
}

type ApiResult = Result<Response, Problem>;

/// Decodes `%XX` and `+` in one query component.
fn decode_component(raw: &str, what: &str) -> Result<String, Problem> {
    let bytes = raw.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'+' => out.push(b' '),
            b'%' => {
                let hex = bytes
                    .get(i + 1..i + 3)
                    .and_then(|h| std::str::from_utf8(h).ok())
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(|| {
                        Problem::invalid(what, format!("bad percent-encoding in {what:?}"))
                    })?;
                out.push(hex);
                i += 2;
            }
            b => out.push(b),
        }
        i += 1;
    }
    String::from_utf8(out)
        .map_err(|_| Problem::invalid(what, format!("{what:?} is not valid UTF-8")))
}

/// A parsed query string: each allowed parameter at most once, nothing else.
struct Query(Vec<(String, String)>);

impl Query {
    fn parse(raw: Option<&str>, allowed: &[&str]) -> Result<Query, Problem> {
        let mut out: Vec<(String, String)> = Vec::new();
        for pair in raw.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            let k = decode_component(k, "query")?;
            let v = decode_component(v, &k)?;
            if !allowed.contains(&k.as_str()) {
                let known = if allowed.is_empty() {
                    "this endpoint takes no parameters".to_owned()
                } else {
                    format!("allowed: {}", allowed.join(", "))
                };
                return Err(Problem::invalid(
                    &k,
                    format!("unknown parameter {k:?} ({known})"),
                ));
            }
            if out.iter().any(|(o, _)| *o == k) {
                return Err(Problem::invalid(&k, format!("parameter {k:?} given twice")));
            }
            out.push((k, v));
        }
        Ok(Query(out))
    }

    fn get(&self, k: &str) -> Option<&str> {
        self.0.iter().find(|(o, _)| o == k).map(|(_, v)| v.as_str())
    }

    fn page_size(&self) -> Result<usize, Problem> {
        let Some(v) = self.get("page_size") else {
            return Ok(DEFAULT_PAGE_SIZE);
        };
        match v.parse::<usize>() {
            Ok(n) if (1..=MAX_PAGE_SIZE).contains(&n) => Ok(n),
            _ => Err(Problem::invalid(
                "page_size",
                format!("`page_size` must be an integer from 1 to {MAX_PAGE_SIZE}, got {v:?}"),
            )),
        }
    }

    fn millis(&self, k: &str) -> Result<Option<i64>, Problem> {
        self.get(k)
            .map(|v| {
                v.parse::<i64>().map_err(|_| {
                    Problem::invalid(
                        k,
                        format!("`{k}` must be an integer (ms since the Unix epoch), got {v:?}"),
                    )
                })
            })
            .transpose()
    }
}

/// Vehicle page tokens: `v1.` and the hex of the last id of the page (opaque to clients).
fn vehicle_token(last_id: &str) -> String {
    let mut s = String::with_capacity(3 + 2 * last_id.len());
    s.push_str("v1.");
    for b in last_id.bytes() {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

fn parse_vehicle_token(token: &str) -> Result<String, Problem> {
    let bad = || {
        Problem::invalid(
            "page_token",
            "`page_token` is not a token this endpoint gave out",
        )
    };
    let hex = token.strip_prefix("v1.").ok_or_else(bad)?;
    if hex.is_empty() || hex.len() % 2 != 0 || hex.len() > 2 * 128 {
        return Err(bad());
    }
    let bytes = (0..hex.len())
        .step_by(2)
        .map(|i| {
            hex.get(i..i + 2)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        })
        .collect::<Option<Vec<u8>>>()
        .ok_or_else(bad)?;
    String::from_utf8(bytes).map_err(|_| bad())
}

fn path_param(p: Result<Path<String>, PathRejection>) -> Result<String, Problem> {
    p.map(|Path(s)| s)
        .map_err(|e| Problem::invalid("id", format!("bad path parameter: {}", e.body_text())))
}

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
    Ok(json(&app.cell.summary_view(&app.hub.trips())?))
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

/// The filters of `/trips` and `/decisions`, validated.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct HistoryQuery {
    pub vehicle_id: Option<String>,
    pub since_ms: Option<i64>,
    pub until_ms: Option<i64>,
    pub page_size: usize,
    pub page_token: Option<String>,
}

const HISTORY_PARAMS: [&str; 5] = [
    "vehicle_id",
    "since_ms",
    "until_ms",
    "page_size",
    "page_token",
];

fn history_query(raw: Option<&str>) -> Result<HistoryQuery, Problem> {
    let q = Query::parse(raw, &HISTORY_PARAMS)?;
    let vehicle_id = match q.get("vehicle_id") {
        Some(v) => Some(
            crate::api::convert::vehicle_id("vehicle_id", v)
                .map_err(|e| Problem::invalid("vehicle_id", e.to_string()))?
                .to_owned(),
        ),
        None => None,
    };
    let since_ms = q.millis("since_ms")?;
    let until_ms = q.millis("until_ms")?;
    if let (Some(s), Some(u)) = (since_ms, until_ms) {
        if u <= s {
            return Err(Problem::invalid(
                "until_ms",
                format!("`until_ms` ({u}) is not after `since_ms` ({s})"),
            ));
        }
    }
    let page_token = match q.get("page_token") {
        Some("") => {
            return Err(Problem::invalid(
                "page_token",
                "`page_token` is empty (omit it for the first page)",
            ))
        }
        Some(t) if t.len() > 512 => {
            return Err(Problem::invalid(
                "page_token",
                "`page_token` is not a token this endpoint gave out",
            ))
        }
        t => t.map(str::to_owned),
    };
    Ok(HistoryQuery {
        vehicle_id,
        since_ms,
        until_ms,
        page_size: q.page_size()?,
        page_token,
    })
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
        admin call. A policy file is fully loaded before it replaces the old policy; requests in \
        flight finish on the old one. A refused swap changes nothing.",
    request_body(content = PolicySwap, content_type = "application/json"),
    security(("admin_token" = [])),
    responses(
        (status = 200, description = "The policy now in use", body = PolicyView),
        (status = 400, description = "Bad body, or a policy that cannot be loaded", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or wrong bearer token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "The server was started without AGDRP_ADMIN_TOKEN", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body over 16 KiB", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "Shutting down", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn put_policy(
    State(app): State<AppState>,
    headers: HeaderMap,
    RawQuery(q): RawQuery,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult {
    use super::admin::{authorise, AuthError};
    let auth = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    authorise(app.cell.config().admin_token.as_deref(), auth).map_err(|e| match e {
        AuthError::Disabled => Problem::new(Kind::AdminDisabled, e.to_string()),
        AuthError::Missing | AuthError::Wrong => {
            Problem::new(Kind::Unauthorized, e.to_string()).with_field("Authorization")
        }
    })?;
    Query::parse(q.as_deref(), &[])?;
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
        Err(super::policy::SwapError::Invalid(m)) => Err(Problem::invalid("policy", m)),
        Err(super::policy::SwapError::Unavailable) => Err(Problem::new(
            Kind::Unavailable,
            "the server is shutting down",
        )),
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
        (status = 200, description = "The event stream; each `data:` is a Frame", body = super::events::Frame, content_type = "text/event-stream"),
        (status = 503, description = "Too many streams open, or shutting down", body = Problem, content_type = "application/problem+json"),
    )
)]
pub(crate) async fn events(State(app): State<AppState>, RawQuery(q): RawQuery) -> ApiResult {
    Query::parse(q.as_deref(), &[])?;
    match super::events::stream(&app.hub) {
        Ok(sse) => Ok(sse.into_response()),
        Err(super::events::Refused::Unavailable) => Err(Problem::new(
            Kind::Unavailable,
            "live events are not available (the server is shutting down)",
        )),
        Err(super::events::Refused::TooMany) => Err(Problem::new(
            Kind::Unavailable,
            format!(
                "{} event streams are open; try again later",
                super::events::MAX_CLIENTS
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_tokens_round_trip_and_junk_is_refused() {
        for id in ["a", "car-1", "ü-☃", &"x".repeat(128)] {
            assert_eq!(
                parse_vehicle_token(&vehicle_token(id)).ok().as_deref(),
                Some(id)
            );
        }
        for bad in ["", "v1.", "v1.zz", "v1.6", "v2.61", "61", "v1.ff"] {
            let p = parse_vehicle_token(bad).unwrap_err();
            assert_eq!((p.status, p.field.as_deref()), (400, Some("page_token")));
        }
    }

    #[test]
    fn queries_are_strict() {
        let q = Query::parse(
            Some("page_size=5&page_token=v1.61"),
            &["page_size", "page_token"],
        )
        .unwrap();
        assert_eq!(q.page_size().unwrap(), 5);
        assert_eq!(q.get("page_token"), Some("v1.61"));
        let p = Query::parse(Some("pagesize=5"), &["page_size"])
            .err()
            .unwrap();
        assert_eq!(p.field.as_deref(), Some("pagesize"));
        let p = Query::parse(Some("page_size=1&page_size=2"), &["page_size"])
            .err()
            .unwrap();
        assert_eq!(p.field.as_deref(), Some("page_size"));
        for bad in ["0", "1001", "-1", "ten", ""] {
            let q = Query::parse(Some(&format!("page_size={bad}")), &["page_size"]).unwrap();
            assert_eq!(
                q.page_size().unwrap_err().field.as_deref(),
                Some("page_size")
            );
        }
        let q = Query::parse(Some("vehicle_id=car%2D1+x"), &["vehicle_id"]).unwrap();
        assert_eq!(q.get("vehicle_id"), Some("car-1 x"));
        assert!(Query::parse(Some("vehicle_id=%zz"), &["vehicle_id"]).is_err());
        let h = history_query(Some("since_ms=10&until_ms=5")).unwrap_err();
        assert_eq!(h.field.as_deref(), Some("until_ms"));
        let h = history_query(Some("since_ms=soon")).unwrap_err();
        assert_eq!(h.field.as_deref(), Some("since_ms"));
    }
}
