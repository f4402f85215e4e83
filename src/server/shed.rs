//! Load shedding for the gRPC listener: a tower layer that answers a call over a limit at
//! once instead of letting it queue (docs/OVERLOAD.md).
//!
//! [`ShedLayer`] wraps every service of the gRPC server (`tonic::transport::Server::layer`).
//! Per call, by its path:
//!
//! - a unary call (and the opening of a `Grants` or reflection stream, whose handler returns
//!   at once) takes a place among its connection's running calls — RESOURCE_EXHAUSTED
//!   (`connection_in_flight`) when there is none — and one among the server's — UNAVAILABLE
//!   (`server_in_flight`), which a client may retry with backoff or elsewhere; a unary call
//!   still running after the request timeout is answered DEADLINE_EXCEEDED (`timeout`);
//! - a `Clock` or `ReportStream` stream takes a place among the server's open streams of its
//!   kind for as long as its answer's body lives (`ReportStream`'s handler runs for the whole
//!   stream, which is why it is neither timed out nor counted among the running calls) —
//!   RESOURCE_EXHAUSTED (`clock_streams`, `report_streams`) when there is none;
//! - `grpc.health.v1.Health` is never shed: a load balancer asking whether the server is up
//!   must hear it, overloaded or not.
//!
//! Every shed call is counted in `agdrp_grpc_shed_total{reason}` and, for the methods of
//! `agdrp.v1`, in `agdrp_grpc_requests_total{method,code}` (its handler never ran to count it).
//! A client's own `grpc-timeout` is honoured by tonic beneath this layer. The places are
//! atomics and one map entry per connection with calls running: nothing here waits.

use super::limits::GrpcCaps;
use super::metrics::{grpc_code_name, GRPC_METHODS};
use dashmap::DashMap;
use futures_util::future::BoxFuture;
use http::{Request, Response};
use prometheus::{IntCounterVec, IntGaugeVec};
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;
use tonic::body::Body;
use tonic::transport::server::TcpConnectInfo;
use tonic::Status;

/// The counters the layer moves (clones share the cell's series).
#[derive(Clone)]
pub struct ShedMetrics {
    pub shed: IntCounterVec,
    pub streams_open: IntGaugeVec,
    pub requests: IntCounterVec,
}

impl ShedMetrics {
    /// The cell's own series.
    pub fn of(m: &super::metrics::Metrics) -> Self {
        ShedMetrics {
            shed: m.grpc_shed.clone(),
            streams_open: m.grpc_streams_open.clone(),
            requests: m.grpc_requests.clone(),
        }
    }
}

/// The layer; cheap to clone, every clone shares the same places.
#[derive(Clone)]
pub struct ShedLayer(Arc<Shared>);

struct Shared {
    timeout: Option<Duration>,
    per_connection_cap: usize,
    per_connection: DashMap<SocketAddr, usize>,
    in_flight: Arc<Gate>,
    clock: Arc<Gate>,
    report: Arc<Gate>,
    metrics: ShedMetrics,
}

impl ShedLayer {
    /// A layer enforcing `caps`, cutting unary calls at `timeout` (None: never).
    pub fn new(caps: GrpcCaps, timeout: Option<Duration>, metrics: ShedMetrics) -> Self {
        let gauge = |m: &str| Some(metrics.streams_open.with_label_values(&[m]));
        ShedLayer(Arc::new(Shared {
            timeout,
            per_connection_cap: caps.in_flight_per_connection,
            per_connection: DashMap::new(),
            in_flight: Gate::new(caps.in_flight, None),
            clock: Gate::new(caps.clock_streams, gauge("Clock")),
            report: Gate::new(caps.report_streams, gauge("ReportStream")),
            metrics,
        }))
    }
}

impl<S> tower_layer::Layer<S> for ShedLayer {
    type Service = Shed<S>;
    fn layer(&self, inner: S) -> Shed<S> {
        Shed {
            inner,
            shared: self.0.clone(),
        }
    }
}

/// A count of open places with a cap (and a gauge showing it, for the streams).
struct Gate {
    open: AtomicUsize,
    cap: usize,
    gauge: Option<prometheus::IntGauge>,
}

impl Gate {
    fn new(cap: usize, gauge: Option<prometheus::IntGauge>) -> Arc<Gate> {
        Arc::new(Gate {
            open: AtomicUsize::new(0),
            cap,
            gauge,
        })
    }

    /// A place, or None when all `cap` are taken.
    fn take(self: &Arc<Self>) -> Option<Place> {
        let taken = self.open.fetch_add(1, Ordering::AcqRel);
        let mut place = Place {
            gate: self.clone(),
            shown: false,
        }; // given back on drop, refused or not
        (taken < self.cap).then(|| {
            if let Some(g) = &self.gauge {
                g.inc();
                place.shown = true;
            }
            place
        })
    }
}

/// One taken place of a [`Gate`] (`shown`: counted in its gauge).
struct Place {
    gate: Arc<Gate>,
    shown: bool,
}

impl Drop for Place {
    fn drop(&mut self) {
        self.gate.open.fetch_sub(1, Ordering::AcqRel);
        if let (true, Some(g)) = (self.shown, &self.gate.gauge) {
            g.dec();
        }
    }
}

/// One running call of a connection (its entry goes when the connection's last call ends).
struct ConnPlace {
    shared: Arc<Shared>,
    peer: SocketAddr,
}

impl Drop for ConnPlace {
    fn drop(&mut self) {
        if let dashmap::Entry::Occupied(mut e) = self.shared.per_connection.entry(self.peer) {
            *e.get_mut() -= 1;
            if *e.get() == 0 {
                e.remove();
            }
        }
    }
}

impl Shared {
    fn conn_place(self: &Arc<Self>, peer: SocketAddr) -> Option<ConnPlace> {
        let mut n = self.per_connection.entry(peer).or_insert(0);
        if *n >= self.per_connection_cap {
            return None;
        }
        *n += 1;
        drop(n);
        Some(ConnPlace {
            shared: self.clone(),
            peer,
        })
    }

    /// The answer to a shed call, counted.
    fn shed(&self, method: Option<&'static str>, reason: &str, s: Status) -> Response<Body> {
        self.metrics.shed.with_label_values(&[reason]).inc();
        if let Some(m) = method {
            self.metrics
                .requests
                .with_label_values(&[m, grpc_code_name(s.code())])
                .inc();
        }
        tracing::debug!(method, reason, "gRPC call shed");
        s.into_http()
    }
}

/// What a path is to the layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Unary,
    /// A server-streaming or bidirectional call whose handler returns at once.
    OpensStream,
    Clock,
    ReportStream,
    Health,
}

fn kind(path: &str) -> Kind {
    match path {
        "/agdrp.v1.BaseStation/Clock" => Kind::Clock,
        "/agdrp.v1.BaseStation/ReportStream" => Kind::ReportStream,
        "/agdrp.v1.BaseStation/Grants" => Kind::OpensStream,
        p if p.starts_with("/grpc.health.v1.Health/") => Kind::Health,
        p if p.starts_with("/grpc.reflection.") => Kind::OpensStream,
        _ => Kind::Unary,
    }
}

/// The `method` label of an `agdrp.v1` path, if it is one of ours.
fn method(path: &str) -> Option<&'static str> {
    let rest = path
        .strip_prefix("/agdrp.v1.BaseStation/")
        .or_else(|| path.strip_prefix("/agdrp.v1.Admin/"))?;
    GRPC_METHODS.iter().copied().find(|m| *m == rest)
}

/// The peer of a plaintext or TLS connection.
fn peer<B>(req: &Request<B>) -> Option<SocketAddr> {
    let x = req.extensions();
    x.get::<TcpConnectInfo>()
        .and_then(TcpConnectInfo::remote_addr)
        .or_else(|| {
            x.get::<tonic::transport::server::TlsConnectInfo<TcpConnectInfo>>()
                .and_then(|i| i.get_ref().remote_addr())
        })
}

/// The service [`ShedLayer`] makes.
#[derive(Clone)]
pub struct Shed<S> {
    inner: S,
    shared: Arc<Shared>,
}

impl<S, B> tower_service::Service<Request<B>> for Shed<S>
where
    S: tower_service::Service<Request<B>, Response = Response<Body>> + Send + 'static,
    S::Future: Send + 'static,
    B: Send + 'static,
{
    type Response = Response<Body>;
    type Error = S::Error;
    type Future = BoxFuture<'static, Result<Response<Body>, S::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: Request<B>) -> Self::Future {
        let sh = &self.shared;
        let path = req.uri().path();
        let m = method(path);
        let ready = |r: Response<Body>| -> Self::Future { Box::pin(async move { Ok(r) }) };
        match kind(path) {
            Kind::Health => Box::pin(self.inner.call(req)),
            k @ (Kind::Clock | Kind::ReportStream) => {
                let (gate, reason) = match k {
                    Kind::Clock => (&sh.clock, "clock_streams"),
                    _ => (&sh.report, "report_streams"),
                };
                let Some(place) = gate.take() else {
                    let s = Status::resource_exhausted(format!(
                        "{} {} streams are open on this server; try again later",
                        gate.cap,
                        m.unwrap_or("such")
                    ));
                    return ready(sh.shed(m, reason, s));
                };
                let f = self.inner.call(req);
                Box::pin(async move {
                    let r = f.await?;
                    Ok(r.map(|b| {
                        Body::new(Held {
                            inner: b,
                            _place: place,
                        })
                    }))
                })
            }
            k @ (Kind::Unary | Kind::OpensStream) => {
                let conn = match peer(&req) {
                    Some(p) => match sh.conn_place(p) {
                        Some(c) => Some(c),
                        None => {
                            let s = Status::resource_exhausted(format!(
                                "{} calls are running on this connection; spread them over \
                                 more connections or wait for answers",
                                sh.per_connection_cap
                            ));
                            return ready(sh.shed(m, "connection_in_flight", s));
                        }
                    },
                    None => None,
                };
                let Some(place) = sh.in_flight.take() else {
                    let s = Status::unavailable("the server is overloaded; retry with backoff");
                    return ready(sh.shed(m, "server_in_flight", s));
                };
                let f = self.inner.call(req);
                let timeout = sh.timeout.filter(|_| k == Kind::Unary);
                let shared = sh.clone();
                Box::pin(async move {
                    let _held = (conn, place);
                    let Some(t) = timeout else { return f.await };
                    match tokio::time::timeout(t, f).await {
                        Ok(r) => r,
                        Err(_) => {
                            let s = Status::deadline_exceeded(format!(
                                "the call ran past the server's {t:?} request timeout"
                            ));
                            Ok(shared.shed(m, "timeout", s))
                        }
                    }
                })
            }
        }
    }
}

/// A stream's answer body holding its place until the stream ends.
struct Held<B> {
    inner: B,
    _place: Place,
}

impl<B: http_body::Body + Unpin> http_body::Body for Held<B> {
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<B::Data>, B::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_told_apart_and_only_our_methods_are_labelled() {
        assert_eq!(kind("/agdrp.v1.BaseStation/Clock"), Kind::Clock);
        assert_eq!(
            kind("/agdrp.v1.BaseStation/ReportStream"),
            Kind::ReportStream
        );
        assert_eq!(kind("/agdrp.v1.BaseStation/NextHop"), Kind::Unary);
        assert_eq!(kind("/grpc.health.v1.Health/Watch"), Kind::Health);
        assert_eq!(
            kind("/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo"),
            Kind::OpensStream
        );
        assert_eq!(method("/agdrp.v1.Admin/SetPolicy"), Some("SetPolicy"));
        assert_eq!(method("/agdrp.v1.BaseStation/Nope"), None);
        assert_eq!(method("/other.Service/Attach"), None);
    }

    /// Answers OK at once, except `NextHop`, which waits for a permit of `hold`.
    #[derive(Clone)]
    struct Inner(Arc<tokio::sync::Semaphore>);

    impl tower_service::Service<Request<()>> for Inner {
        type Response = Response<Body>;
        type Error = std::convert::Infallible;
        type Future = BoxFuture<'static, Result<Response<Body>, Self::Error>>;
        fn poll_ready(&mut self, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Ready(Ok(()))
        }
        fn call(&mut self, req: Request<()>) -> Self::Future {
            let hold = self.0.clone();
            let slow = req.uri().path().ends_with("/NextHop");
            Box::pin(async move {
                if slow {
                    let _ = hold.acquire().await;
                }
                Ok(Response::new(Body::default()))
            })
        }
    }

    fn call_from(port: u16, path: &str) -> Request<()> {
        let mut r = Request::builder().uri(path).body(()).unwrap();
        r.extensions_mut().insert(TcpConnectInfo {
            local_addr: None,
            remote_addr: Some(SocketAddr::from(([127, 0, 0, 1], port))),
        });
        r
    }

    fn code(r: &Response<Body>) -> Option<&str> {
        r.headers().get("grpc-status").and_then(|v| v.to_str().ok())
    }

    #[tokio::test]
    async fn calls_past_the_connection_or_server_cap_are_refused_at_once_and_a_slow_one_times_out()
    {
        use tower_layer::Layer;
        use tower_service::Service;
        let m = super::super::metrics::Metrics::new(&[], "aoi-aware");
        let caps = GrpcCaps {
            in_flight_per_connection: 1,
            in_flight: 2,
            clock_streams: 1,
            report_streams: 1,
        };
        let timeout = Duration::from_millis(100);
        let layer = ShedLayer::new(caps, Some(timeout), ShedMetrics::of(&m));
        let hold = Arc::new(tokio::sync::Semaphore::new(0));
        let mut svc = layer.layer(Inner(hold.clone()));
        const HOP: &str = "/agdrp.v1.BaseStation/NextHop";
        let slow_a = svc.call(call_from(1, HOP));
        // The same connection again: refused at once.
        let r = svc.call(call_from(1, HOP)).await.unwrap();
        assert_eq!(code(&r), Some("8"), "RESOURCE_EXHAUSTED");
        let slow_b = svc.call(call_from(2, HOP));
        // A third connection finds the server's two places taken.
        let r = svc.call(call_from(3, HOP)).await.unwrap();
        assert_eq!(code(&r), Some("14"), "UNAVAILABLE");
        // Health is never shed.
        let r = svc.call(call_from(1, "/grpc.health.v1.Health/Check"));
        assert_eq!(code(&r.await.unwrap()), None);
        // The slow call is cut at the timeout; its places are free again.
        let started = tokio::time::Instant::now();
        let r = slow_a.await.unwrap();
        assert_eq!(code(&r), Some("4"), "DEADLINE_EXCEEDED");
        assert!(started.elapsed() < 10 * timeout);
        hold.add_permits(1);
        assert_eq!(code(&slow_b.await.unwrap()), None);
        let again = svc.call(call_from(1, "/agdrp.v1.BaseStation/Attach"));
        assert_eq!(code(&again.await.unwrap()), None);
        let shed = |r: &str| m.grpc_shed.with_label_values(&[r]).get();
        assert_eq!(
            (
                shed("connection_in_flight"),
                shed("server_in_flight"),
                shed("timeout")
            ),
            (1, 1, 1)
        );
        let hops = |c: &str| m.grpc_requests.with_label_values(&["NextHop", c]).get();
        assert_eq!(
            (
                hops("RESOURCE_EXHAUSTED"),
                hops("UNAVAILABLE"),
                hops("DEADLINE_EXCEEDED")
            ),
            (1, 1, 1)
        );
        let layer = layer.0.clone();
        assert!(
            layer.per_connection.is_empty(),
            "no entry outlives its calls"
        );
        assert_eq!(layer.in_flight.open.load(Ordering::Acquire), 0);
    }

    #[test]
    fn a_gate_refuses_past_its_cap_and_gives_places_back() {
        let g = Gate::new(2, None);
        let (a, b) = (g.take(), g.take());
        assert!(a.is_some() && b.is_some());
        assert!(g.take().is_none());
        drop(a);
        assert!(g.take().is_some());
        drop(b);
        assert_eq!(g.open.load(Ordering::Acquire), 0);
    }
}
