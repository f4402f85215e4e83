//! The HTTP request limits, as one axum middleware in front of every route
//! (docs/OVERLOAD.md).
//!
//! A request takes a place among the running requests or is answered 503 with `Retry-After`
//! at once (`agdrp_http_shed_total{reason="in_flight"}`): shed, not queued behind the ones
//! that made the server slow. One still running after the request timeout is answered 503
//! (`reason="timeout"`); its handler's future is dropped (a policy swap that was loading goes
//! on in its own thread and may still land: `GET /api/v1/policy` tells). Exempt:
//! `/api/v1/events` (a stream that lives as long as its client; its own caps are in
//! `super::frames`), and the operations routes `/metrics`, `/healthz`, `/readyz`, which are
//! cheap and must answer exactly when the server is busiest (a liveness probe that fails
//! under load restarts the pod that was serving it).

use super::problem::{Kind, Problem};
use axum::extract::{Request, State};
use axum::http::{header, HeaderValue};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use prometheus::IntCounter;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The shared state of the middleware.
#[derive(Clone)]
pub struct Guard(Arc<Inner>);

struct Inner {
    running: AtomicUsize,
    max_in_flight: usize,
    timeout: Option<Duration>,
    shed_in_flight: IntCounter,
    shed_timeout: IntCounter,
}

impl Guard {
    /// With the limits of `t`, counting in the cell's `m`.
    pub fn new(
        t: &crate::server::limits::TransportLimits,
        m: &crate::server::metrics::Metrics,
    ) -> Self {
        Guard(Arc::new(Inner {
            running: AtomicUsize::new(0),
            max_in_flight: t.http_max_in_flight,
            timeout: crate::server::limits::TransportLimits::nonzero(t.http_request_timeout),
            shed_in_flight: m.http_shed.with_label_values(&["in_flight"]),
            shed_timeout: m.http_shed.with_label_values(&["timeout"]),
        }))
    }
}

/// Gives a running request's place back.
struct Running(Guard);

impl Drop for Running {
    fn drop(&mut self) {
        self.0 .0.running.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Whether `path` bypasses the limits (see the module's documentation).
fn exempt(path: &str) -> bool {
    matches!(path, "/api/v1/events" | "/metrics" | "/healthz" | "/readyz")
}

/// 503 with `Retry-After: 1`.
fn unavailable(detail: String) -> Response {
    let mut r = Problem::new(Kind::Unavailable, detail).into_response();
    r.headers_mut()
        .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
    r
}

/// The middleware (`axum::middleware::from_fn_with_state`).
pub async fn limit(State(g): State<Guard>, req: Request, next: Next) -> Response {
    if exempt(req.uri().path()) {
        return next.run(req).await;
    }
    let taken = g.0.running.fetch_add(1, Ordering::AcqRel);
    let _running = Running(g.clone());
    if taken >= g.0.max_in_flight {
        g.0.shed_in_flight.inc();
        return unavailable(format!(
            "{} requests are running; try again in a second",
            g.0.max_in_flight
        ));
    }
    let Some(t) = g.0.timeout else {
        return next.run(req).await;
    };
    match tokio::time::timeout(t, next.run(req)).await {
        Ok(r) => r,
        Err(_) => {
            g.0.shed_timeout.inc();
            unavailable(format!("the request ran past the server's {t:?} timeout"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::body::Body;
    use axum::http::StatusCode;
    use axum::routing::get;
    use tower_service::Service;

    fn req(path: &str) -> axum::http::Request<Body> {
        axum::http::Request::builder()
            .uri(path)
            .body(Body::empty())
            .unwrap()
    }

    #[tokio::test]
    async fn a_request_past_the_cap_is_503_at_once_and_a_slow_one_is_cut_at_the_timeout() {
        let m = crate::server::metrics::Metrics::new(&[], "aoi-aware");
        let t = crate::server::limits::TransportLimits {
            http_max_in_flight: 1,
            http_request_timeout: Duration::from_millis(100),
            ..Default::default()
        };
        let g = Guard::new(&t, &m);
        let hold = Arc::new(tokio::sync::Semaphore::new(0));
        let h = hold.clone();
        let app: axum::Router = axum::Router::new()
            .route(
                "/slow",
                get(move || async move {
                    let _ = h.acquire().await;
                    "late"
                }),
            )
            .route("/fast", get(|| async { "ok" }))
            .route("/healthz", get(|| async { "ok" }))
            .layer(axum::middleware::from_fn_with_state(g.clone(), limit));
        let slow = tokio::spawn(app.clone().call(req("/slow")));
        while g.0.running.load(Ordering::Acquire) == 0 {
            tokio::task::yield_now().await;
        }
        let r = app.clone().call(req("/fast")).await.unwrap();
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(r.headers().get(header::RETRY_AFTER).unwrap(), "1");
        let r = app.clone().call(req("/healthz")).await.unwrap();
        assert_eq!(r.status(), StatusCode::OK, "operations routes are exempt");
        let r = slow.await.unwrap().unwrap();
        assert_eq!(
            r.status(),
            StatusCode::SERVICE_UNAVAILABLE,
            "cut at the timeout"
        );
        let r = app.clone().call(req("/fast")).await.unwrap();
        assert_eq!(r.status(), StatusCode::OK, "the place was given back");
        let shed = |r: &str| m.http_shed.with_label_values(&[r]).get();
        assert_eq!((shed("in_flight"), shed("timeout")), (1, 1));
    }

    #[test]
    fn only_the_event_stream_and_the_operations_routes_are_exempt() {
        for p in ["/api/v1/events", "/metrics", "/healthz", "/readyz"] {
            assert!(exempt(p), "{p}");
        }
        for p in ["/", "/api/v1/summary", "/api/v1/policy", "/api/v1/events/x"] {
            assert!(!exempt(p), "{p}");
        }
    }
}
