//! The operations HTTP listener (axum): `GET /metrics`, `GET /healthz`, `GET /readyz`.
//!
//! `/metrics` renders the cell's private registry in the Prometheus text format
//! ([`CellHandle::render_metrics`]); `/healthz` answers 200 while the process runs; `/readyz`
//! answers 200 only while the gRPC health is SERVING (the first slot has run and shutdown has
//! not begun), else 503. It serves on a listener the caller bound and stops with the gRPC
//! server ([`super::run_cell`]).

use super::state::CellHandle;
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The content type of the Prometheus text exposition format.
pub const METRICS_CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

#[derive(Clone)]
struct Ops {
    cell: CellHandle,
    serving: Arc<AtomicBool>,
}

/// The router; `serving` mirrors the gRPC health (true exactly while SERVING).
pub fn router(cell: CellHandle, serving: Arc<AtomicBool>) -> Router {
    Router::new()
        .route("/metrics", get(metrics))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .with_state(Ops { cell, serving })
}

async fn metrics(State(ops): State<Ops>) -> impl IntoResponse {
    let body = ops.cell.render_metrics();
    ([(header::CONTENT_TYPE, METRICS_CONTENT_TYPE)], body)
}

async fn healthz() -> impl IntoResponse {
    (StatusCode::OK, "ok\n")
}

async fn readyz(State(ops): State<Ops>) -> impl IntoResponse {
    if ops.serving.load(Ordering::Acquire) {
        (StatusCode::OK, "ready\n")
    } else {
        (StatusCode::SERVICE_UNAVAILABLE, "not ready\n")
    }
}
