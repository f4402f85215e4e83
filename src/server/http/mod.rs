//! The HTTP listener (axum): operations (`/metrics`, `/healthz`, `/readyz`), the REST API
//! under `/api/v1` ([`super::rest`]), its OpenAPI document ([`super::openapi`]), the live
//! event stream ([`super::frames`]) and the dashboard page (`/`).
//!
//! `/metrics` renders the cell's private registry in the Prometheus text format
//! (`CellHandle::render_metrics`); `/healthz` answers 200 while the process runs; `/readyz`
//! answers 200 only while the gRPC health is SERVING (the first slot has run and shutdown has
//! not begun), else 503. It serves on a listener the caller bound and stops with the gRPC
//! server ([`crate::server::run_cell`]).
//!
//! Every request passes the limits of [`guard`] (running requests, a request timeout), and
//! [`serve`] serves the router connection by connection (a header-read timeout, a connection
//! cap); see docs/OVERLOAD.md.
//!
//! Every route is in one table ([`ROUTES`]); the router is built from it, and the OpenAPI
//! document lists exactly the same (method, path) pairs (a test checks both ways). Unknown
//! paths and methods are RFC 9457 problems.

pub mod cells;
pub mod fcd;
pub mod frames;
pub mod guard;
pub mod history;
pub mod incidents;
pub mod openapi;
pub mod problem;
pub mod query;
pub mod rest;
pub mod serve;
pub mod state;
pub mod views;

use crate::server::admin_auth::AdminGate;
use crate::server::cell::CellHandle;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{header, HeaderValue, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, put, MethodRouter};
use axum::Router;
use problem::{Kind, Problem};
pub use state::AppState;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The content type of the Prometheus text exposition format.
pub const METRICS_CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// One registered route.
pub struct Route {
    pub method: Method,
    /// The path in OpenAPI (and axum 0.8) syntax, `{param}`.
    pub path: &'static str,
    handler: fn() -> MethodRouter<AppState>,
}

macro_rules! route {
    ($m:ident, $verb:ident, $path:literal, $h:expr) => {
        Route {
            method: Method::$m,
            path: $path,
            handler: || $verb($h),
        }
    };
}

/// Every route the HTTP listener serves.
pub static ROUTES: &[Route] = &[
    route!(GET, get, "/", dashboard_page),
    route!(GET, get, "/dashboard/app.js", dashboard_js),
    route!(GET, get, "/dashboard/style.css", dashboard_css),
    route!(GET, get, "/metrics", metrics),
    route!(GET, get, "/healthz", healthz),
    route!(GET, get, "/readyz", readyz),
    route!(GET, get, "/api/v1/summary", rest::summary),
    route!(GET, get, "/api/v1/cells", cells::cells),
    route!(GET, get, "/api/v1/network", rest::network),
    route!(GET, get, "/api/v1/roads", rest::roads),
    route!(GET, get, "/api/v1/roads/{id}", rest::road),
    route!(GET, get, "/api/v1/incidents", incidents::incidents),
    route!(GET, get, "/api/v1/vehicles", rest::vehicles),
    route!(GET, get, "/api/v1/vehicles/{id}", rest::vehicle),
    route!(GET, get, "/api/v1/trips", rest::trips),
    route!(GET, get, "/api/v1/decisions", rest::decisions),
    route!(GET, get, "/api/v1/policy", rest::get_policy),
    route!(PUT, put, "/api/v1/policy", rest::put_policy),
    route!(GET, get, "/api/v1/events", rest::events),
    route!(GET, get, "/api/v1/fcd", fcd::fcd),
    route!(GET, get, "/api/v1/openapi.json", openapi::document),
];

/// The router; `serving` mirrors the gRPC health (true exactly while SERVING). Starts the
/// dashboard's event producer on the current runtime; it ends when the cell closes.
pub fn router(cell: CellHandle, serving: Arc<AtomicBool>) -> Router {
    router_with_store(cell, serving, None)
}

/// [`router`] with the database `/api/v1/trips` and `/api/v1/decisions` read from.
pub fn router_with_store(
    cell: CellHandle,
    serving: Arc<AtomicBool>,
    store: Option<crate::store::Store>,
) -> Router {
    let gate = Arc::new(AdminGate::for_cell(&cell));
    router_with_gate(cell, serving, store, gate)
}

/// [`router_with_store`] whose admin route goes through `gate` (the server shares it with the
/// gRPC admin service). Serve it with [`serve::Serve`] (or
/// `into_make_service_with_connect_info::<SocketAddr>()`) so that refusals name the peer, the
/// backoff tells peers apart and event streams are capped per address; without it every peer
/// is `unknown`.
pub fn router_with_gate(
    cell: CellHandle,
    serving: Arc<AtomicBool>,
    store: Option<crate::store::Store>,
    gate: Arc<AdminGate>,
) -> Router {
    let hub = frames::spawn(&cell);
    let guard = guard::Guard::new(&cell.config().transport, cell.metrics());
    let mut r: Router<AppState> = Router::new();
    for route in ROUTES {
        r = r.route(route.path, (route.handler)());
    }
    r.method_not_allowed_fallback(method_not_allowed)
        .fallback(no_such_route)
        .layer(DefaultBodyLimit::max(rest::MAX_POLICY_BODY))
        .layer(axum::middleware::from_fn_with_state(guard, guard::limit))
        .with_state(AppState {
            cell,
            serving,
            hub,
            store,
            admin: gate,
        })
}

async fn no_such_route(uri: Uri) -> Problem {
    Problem::new(
        Kind::NoSuchRoute,
        format!(
            "no route {:?}; the API is described at /api/v1/openapi.json",
            uri.path()
        ),
    )
}

async fn method_not_allowed(method: Method, uri: Uri) -> Problem {
    Problem::new(
        Kind::MethodNotAllowed,
        format!("{method} is not allowed on {:?}", uri.path()),
    )
}

#[utoipa::path(
    get,
    path = "/metrics",
    tag = "operations",
    summary = "Prometheus metrics",
    responses((status = 200, description = "Text exposition format 0.0.4", body = String, content_type = "text/plain; version=0.0.4"))
)]
pub(crate) async fn metrics(State(app): State<AppState>) -> impl IntoResponse {
    let body = app.cell.render_metrics();
    ([(header::CONTENT_TYPE, METRICS_CONTENT_TYPE)], body)
}

#[utoipa::path(
    get,
    path = "/healthz",
    tag = "operations",
    summary = "Liveness: 200 while the process runs",
    responses((status = 200, description = "Alive", body = String, content_type = "text/plain"))
)]
pub(crate) async fn healthz() -> impl IntoResponse {
    (StatusCode::OK, "ok\n")
}

#[utoipa::path(
    get,
    path = "/readyz",
    tag = "operations",
    summary = "Readiness: 200 while the gRPC health is SERVING",
    responses(
        (status = 200, description = "Serving", body = String, content_type = "text/plain"),
        (status = 503, description = "Not serving (starting, or shutting down)", body = String, content_type = "text/plain"),
    )
)]
pub(crate) async fn readyz(State(app): State<AppState>) -> impl IntoResponse {
    if app.serving.load(Ordering::Acquire) {
        (StatusCode::OK, "ready\n")
    } else {
        (StatusCode::SERVICE_UNAVAILABLE, "not ready\n")
    }
}

/// The page's policy: nothing from outside this server, no inline script.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
                   connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

fn asset(content_type: &'static str, body: &'static str) -> Response {
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    r
}

#[utoipa::path(
    get,
    path = "/",
    tag = "dashboard",
    summary = "The live dashboard",
    responses((status = 200, description = "The page (embedded in the binary)", body = String, content_type = "text/html"))
)]
pub(crate) async fn dashboard_page() -> Response {
    asset(
        "text/html; charset=utf-8",
        include_str!("dashboard/index.html"),
    )
}

#[utoipa::path(
    get,
    path = "/dashboard/app.js",
    tag = "dashboard",
    summary = "The dashboard's script",
    responses((status = 200, description = "JavaScript", body = String, content_type = "text/javascript"))
)]
pub(crate) async fn dashboard_js() -> Response {
    asset(
        "text/javascript; charset=utf-8",
        include_str!("dashboard/app.js"),
    )
}

#[utoipa::path(
    get,
    path = "/dashboard/style.css",
    tag = "dashboard",
    summary = "The dashboard's style sheet",
    responses((status = 200, description = "CSS", body = String, content_type = "text/css"))
)]
pub(crate) async fn dashboard_css() -> Response {
    asset(
        "text/css; charset=utf-8",
        include_str!("dashboard/style.css"),
    )
}
