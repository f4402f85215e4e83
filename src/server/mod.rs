//! The base-station server: the live cell behind a gRPC API, driven by a slot clock.
//!
//! [`run`] serves `agdrp.v1.BaseStation` ([`grpc`]), `grpc.health.v1` and server reflection
//! (`grpc.reflection.v1` and `v1alpha`) behind the load-shedding layer ([`shed`], [`limits`]) on
//! a listener the caller bound (so port 0 works and the caller knows the address), and runs the
//! slot clock ([`clock`]) that ticks the cell ([`state`], [`ops`]). Health is NOT_SERVING until
//! the clock has run its first slot, SERVING while it runs, and NOT_SERVING again as soon as
//! shutdown begins; then the server stops accepting, ends the grant streams, and gives in-flight
//! calls a bounded grace to finish.
//!
//! With an HTTP listener ([`Listeners::bind_with_http`]) it also serves `/metrics` ([`metrics`]),
//! `/healthz`, `/readyz`, the REST API and the dashboard ([`http`]); that listener stops with the
//! gRPC one.
//!
//! The live cell ([`cell`]) owns all state of the base station and tells the rest —
//! persistence ([`persist`]), the dashboard, the `Clock` streams, the metrics — through one
//! event stream; [`shutdown`] is the one signal every task of the server ends on.

pub mod admin;
pub mod admin_auth;
pub mod admin_guard;
pub mod cell;
pub mod clock;
pub mod cluster;
pub mod config;
pub mod durability;
pub mod grpc;
pub mod http;
pub mod identity;
pub mod limits;
pub mod metrics;
pub mod persist;
pub mod policy;
pub mod policy_dir;
pub mod secret;
pub mod shed;
pub mod shutdown;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_guard;
pub mod tls;

pub use cell::CellHandle;
pub use config::{CellError, ServerConfig, ServerError};

use crate::api::pb::base_station_server::BaseStationServer;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use tokio::net::TcpListener;
use tokio_stream::StreamExt;
use tonic_health::ServingStatus;

/// Largest request the server decodes (a report is well under 1 KiB).
pub const MAX_REQUEST_BYTES: usize = 64 * 1024;

/// The sockets the server serves on, bound by the caller.
pub struct Listeners {
    pub grpc: TcpListener,
    /// The operations HTTP listener (`/metrics`, `/healthz`, `/readyz`), if any.
    pub http: Option<TcpListener>,
}

impl Listeners {
    /// Binds the gRPC listener only (`127.0.0.1:0` picks a free port).
    pub async fn bind(grpc: SocketAddr) -> std::io::Result<Self> {
        Ok(Listeners {
            grpc: TcpListener::bind(grpc).await?,
            http: None,
        })
    }

    /// Binds the gRPC and the HTTP listeners (port 0 picks a free port for either).
    pub async fn bind_with_http(grpc: SocketAddr, http: SocketAddr) -> std::io::Result<Self> {
        Ok(Listeners {
            grpc: TcpListener::bind(grpc).await?,
            http: Some(TcpListener::bind(http).await?),
        })
    }

    /// The address the gRPC listener is bound to.
    pub fn grpc_addr(&self) -> std::io::Result<SocketAddr> {
        self.grpc.local_addr()
    }

    /// The address the HTTP listener is bound to (`None` without one).
    pub fn http_addr(&self) -> std::io::Result<Option<SocketAddr>> {
        self.http.as_ref().map(TcpListener::local_addr).transpose()
    }
}

const SERVICE: &str = "agdrp.v1.BaseStation";

/// The gRPC health reporter and its mirror for `/readyz`.
#[derive(Clone)]
struct Health {
    reporter: tonic_health::server::HealthReporter,
    serving: Arc<AtomicBool>,
}

async fn set_health(h: &Health, s: ServingStatus) {
    h.serving.store(
        s == ServingStatus::Serving,
        std::sync::atomic::Ordering::Release,
    );
    h.reporter.set_service_status("", s).await;
    h.reporter.set_service_status(SERVICE, s).await;
}

/// Runs the server until `shutdown` resolves, then drains and returns.
pub async fn run(
    config: ServerConfig,
    listeners: Listeners,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    let cell = CellHandle::new(config)?;
    run_cell(cell, listeners, shutdown).await
}

/// Sets SERVING once the cell has ended its first slot, and NOT_SERVING at the shutdown
/// signal (or when the cell closes first).
async fn follow_health(
    mut slots: tokio::sync::broadcast::Receiver<cell::events::SlotEnded>,
    health: Health,
    mut stop: shutdown::Listener,
) {
    use tokio::sync::broadcast::error::RecvError;
    let first_slot = async {
        match slots.recv().await {
            Ok(_) | Err(RecvError::Lagged(_)) => true,
            Err(RecvError::Closed) => false,
        }
    };
    tokio::select! {
        up = first_slot => if up {
            set_health(&health, ServingStatus::Serving).await;
            tracing::info!("serving");
        },
        () = stop.recv() => {}
    }
    drop(slots);
    stop.recv().await;
    set_health(&health, ServingStatus::NotServing).await;
}

/// [`run`] on a cell built by the caller (who can keep a handle to inspect it).
///
/// Shutdown, in order: health NOT_SERVING and the cell closed (no new work; grant streams,
/// `Clock` streams and dashboard events end) and the one signal fired (the clock, snapshots
/// and HTTP stop); the gRPC listener drains in-flight calls within the grace, then HTTP; the
/// cell ends the trips still open and closes its durable queue; and the server waits for
/// every task — persistence flushing the database last — to finish.
pub async fn run_cell(
    cell: CellHandle,
    listeners: Listeners,
    shutdown: impl Future<Output = ()>,
) -> Result<(), ServerError> {
    // Read first: a bad certificate stops the start before anything runs.
    let tls = match &cell.config().tls {
        Some(t) => {
            tracing::info!(mutual = t.is_mutual(), "gRPC speaks TLS");
            Some(t.server_config()?)
        }
        None => None,
    };
    let (reporter, health_service) = tonic_health::server::health_reporter();
    let health = Health {
        reporter,
        serving: Arc::new(AtomicBool::new(false)),
    };
    set_health(&health, ServingStatus::NotServing).await;
    let health_service = health_service.max_decoding_message_size(MAX_REQUEST_BYTES);
    // Both reflection versions: grpcurl and most tools speak v1, older clients only v1alpha.
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(crate::api::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let refl_err =
        |e: tonic_reflection::server::Error| ServerError::Config(format!("reflection: {e}"));
    let reflection_v1 = reflection()
        .build_v1()
        .map_err(refl_err)?
        .max_decoding_message_size(MAX_REQUEST_BYTES);
    let reflection_v1alpha = reflection()
        .build_v1alpha()
        .map_err(refl_err)?
        .max_decoding_message_size(MAX_REQUEST_BYTES);
    let addr = listeners.grpc_addr()?;
    let grace = cell.config().shutdown_grace;
    let signal = shutdown::Shutdown::new();
    let persist = match cell.config().database.clone() {
        Some(url) => {
            let p = persist::open(&cell, url.expose(), signal.done()).await?;
            tokio::spawn(persist::snapshots(
                cell.clone(),
                p.writer.clone(),
                cell.config().snapshot_interval,
                signal.listener(),
            ));
            tokio::spawn(persist::retention(
                p.store.clone(),
                cell.clone(),
                cell.config().retention.clone(),
                signal.listener(),
            ));
            Some(p)
        }
        None => None,
    };
    // One cell of a city: estimates and liveness over NATS, until the signal; it deletes its
    // heartbeat on the way out, and the server waits for that.
    if let Some(cluster) = cell.cluster().cloned() {
        let (cell, stop, done) = (cell.clone(), signal.listener(), signal.done());
        tokio::spawn(async move {
            cluster.run(cell, stop).await;
            drop(done);
        });
    }
    // Subscribed before the clock starts, so that its first slot is heard.
    if let Some(slots) = cell.subscribe_slots() {
        tokio::spawn(follow_health(slots, health.clone(), signal.listener()));
    }
    let clock = {
        let (health, ticks) = (
            health.clone(),
            clock::spawn(cell.clone(), signal.listener())?,
        );
        tokio::spawn(async move {
            let Ok(r) = ticks.await else {
                set_health(&health, ServingStatus::NotServing).await;
                tracing::error!("slot clock panicked; health NOT_SERVING");
                return Ok(());
            };
            if let Err(e) = &r {
                // No slots, no service: tell the load balancer before anything else.
                set_health(&health, ServingStatus::NotServing).await;
                tracing::error!(error = %e, "slot clock stopped; health NOT_SERVING");
            }
            r
        })
    };
    // One admin gate for gRPC and REST: a peer throttled on one is throttled on both.
    let gate = Arc::new(admin_auth::AdminGate::for_cell(&cell));
    let http = match listeners.http {
        Some(l) => {
            let http_addr = l.local_addr()?;
            let store = persist.as_ref().map(|p| p.store.clone());
            let app =
                http::router_with_gate(cell.clone(), health.serving.clone(), store, gate.clone());
            let mut stop = signal.listener();
            tracing::info!(addr = %http_addr, "HTTP listening");
            let serve = http::serve::Serve::new(&cell.config().transport, cell.metrics());
            Some(tokio::spawn(async move {
                serve.run(l, app, async move { stop.recv().await }).await
            }))
        }
        None => None,
    };
    let bs = BaseStationServer::new(grpc::Service::new(cell.clone()))
        .max_decoding_message_size(MAX_REQUEST_BYTES);
    let admin = crate::api::pb::admin_server::AdminServer::new(admin::AdminService::new(
        cell.clone(),
        gate,
    ))
    .max_decoding_message_size(MAX_REQUEST_BYTES);
    tracing::info!(%addr, "gRPC listening");
    let mut draining = signal.listener();
    let begin = async {
        shutdown.await;
        tracing::info!("shutting down: health NOT_SERVING, draining");
        set_health(&health, ServingStatus::NotServing).await;
        cell.close();
        signal.fire();
    };
    let t = &cell.config().transport;
    let mut builder = tonic::transport::Server::builder()
        .max_concurrent_streams(t.grpc_max_concurrent_streams)
        .http2_max_pending_accept_reset_streams(Some(t.grpc_max_pending_resets))
        .http2_keepalive_interval(limits::TransportLimits::nonzero(t.grpc_keepalive_interval))
        .http2_keepalive_timeout(limits::TransportLimits::nonzero(t.grpc_keepalive_timeout))
        .tcp_keepalive(limits::TransportLimits::nonzero(t.tcp_keepalive));
    if let Some(tls) = tls {
        builder = builder.tls_config(tls)?;
    }
    // Not tonic's `timeout` (it would cut `ReportStream`, whose handler runs for the whole
    // stream) nor its per-connection limit (it queues, or sheds uncounted): `shed` does both.
    let shed = shed::ShedLayer::new(
        cell.config().grpc_caps(),
        limits::TransportLimits::nonzero(t.grpc_request_timeout),
        shed::ShedMetrics::of(cell.metrics()),
    );
    let serve = builder
        .layer(shed)
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(bs)
        .add_service(admin)
        .serve_with_incoming_shutdown(
            // Small request/answer pairs: Nagle + delayed ACK would add ~40 ms to each.
            tokio_stream::wrappers::TcpListenerStream::new(listeners.grpc).map(|s| {
                if let Ok(s) = &s {
                    let _ = s.set_nodelay(true);
                }
                s
            }),
            begin,
        );
    let grace_expired = async {
        draining.recv().await;
        tokio::time::sleep(grace).await;
    };
    let result = tokio::select! {
        r = serve => r.map_err(ServerError::from),
        () = grace_expired => {
            tracing::warn!(?grace, "shutdown grace expired; closing remaining connections");
            Ok(())
        }
    };
    drop(draining);
    // Whether it drained or failed, nothing new starts from here (both are idempotent).
    cell.close();
    signal.fire();
    if let Some(mut http) = http {
        // The gRPC side has drained (or its grace ran out); give HTTP what is left of it.
        match tokio::time::timeout(grace, &mut http).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => tracing::error!(error = %e, "HTTP server failed"),
            Ok(Err(e)) => tracing::error!(error = %e, "HTTP server panicked"),
            Err(_) => {
                tracing::warn!(?grace, "HTTP shutdown grace expired; closing connections");
                http.abort();
            }
        }
    }
    if let Err(e) = clock.await {
        tracing::error!(error = %e, "slot clock panicked");
    }
    // Everything accepted reaches the database before we return.
    // With resume, the live trips stay open for the next run to suspend (a rolling restart
    // strands nobody); without, they end as `shutdown`.
    let open = if cell.resumes() {
        let n = cell.attached();
        if n > 0 {
            tracing::info!(
                trips = n,
                "trips left open for their vehicles to resume after the restart"
            );
        }
        0
    } else {
        cell.end_open_trips(tokio::time::Instant::now() + grace)
            .await
    };
    cell.close_durable();
    let written = match persist {
        Some(p) => p.task.await.ok().flatten(),
        None => None,
    };
    if !signal.complete(grace).await {
        tracing::warn!(
            ?grace,
            "some server tasks were still running after the grace"
        );
    }
    let m = cell.metrics();
    tracing::info!(
        slots = m.slots_total(),
        overruns = m.slot_overruns.get(),
        reports = m.reports_accepted.get(),
        trips_left_open = open,
        database_rows = written.map(|w| w.written.total()),
        "stopped"
    );
    result
}
