//! The real server in-process on 127.0.0.1:0 (gRPC and HTTP), for the integration tests.
//!
//! [`Server::start_with`] binds both listeners on free ports, runs `agdrp::server::run_cell`
//! on a cell built from the given config (the test keeps a handle on it), and
//! [`Server::shutdown`] stops it gracefully and checks it returned `Ok`. Every wait is bounded.

use super::vehicles::Vehicles;
use agdrp::api::pb;
use agdrp::api::pb::base_station_client::BaseStationClient;
use agdrp::cli::load_scenario;
use agdrp::server::{CellHandle, Listeners, ServerConfig, ServerError};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tonic::transport::Channel;
use tonic::Streaming;

/// How long any one step of a test may take before it fails.
const STEP: Duration = Duration::from_secs(30);

/// `f`, or a panic if it takes longer than 20 s (every await of a server test is bounded).
pub async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(20), f)
        .await
        .expect("timed out after 20 s")
}

/// `tiny` with 100 ms slots run 10× fast (10 ms of wall time per slot), a grant usable for 50
/// slots (0.5 s: these machines are loaded) and a 500 ms shutdown grace. Its tests place
/// vehicles wherever they like, many from one address: the admission caps and the
/// plausibility slack are opened wide here, and `tests/vehicle_abuse.rs` checks them (against
/// the binary's defaults).
pub fn tiny() -> ServerConfig {
    let mut cfg = guarded();
    cfg.limits.max_vehicles = Some(10_000);
    cfg.limits.max_vehicles_per_peer = Some(10_000);
    cfg.limits.position_slack_m = 1e6;
    cfg
}

/// [`tiny`] with the default vehicle limits.
pub fn guarded() -> ServerConfig {
    let mut cfg = ServerConfig::new(load_scenario("tiny").expect("the built-in tiny scenario"));
    cfg.slot_ms = 100.0;
    cfg.time_scale = 10.0;
    cfg.grant_grace_slots = 50;
    cfg.shutdown_grace = Duration::from_millis(500);
    cfg
}

/// A running server.
pub struct Server {
    pub grpc: SocketAddr,
    pub http: SocketAddr,
    pub cell: CellHandle,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<(), ServerError>>,
}

impl Server {
    /// Starts a server for `cfg` on free ports.
    pub async fn start_with(cfg: ServerConfig) -> Server {
        let any: SocketAddr = "127.0.0.1:0".parse().expect("an address");
        let listeners = Listeners::bind_with_http(any, any)
            .await
            .expect("binding 127.0.0.1:0");
        let grpc = listeners.grpc_addr().expect("the gRPC address");
        let http = listeners
            .http_addr()
            .expect("the HTTP address")
            .expect("an HTTP listener");
        let cell = CellHandle::new(cfg).expect("a valid test configuration");
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(agdrp::server::run_cell(cell.clone(), listeners, async {
            let _ = rx.await;
        }));
        Server {
            grpc,
            http,
            cell,
            stop: Some(tx),
            task,
        }
    }

    /// Waits (bounded) until `/readyz` answers 200.
    pub async fn ready(&self) {
        within(async {
            while super::http::get(self.http, "/readyz").await.status != 200 {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        })
        .await
    }

    /// `http://` + the gRPC address.
    pub fn url(&self) -> String {
        format!("http://{}", self.grpc)
    }

    /// A connected `agdrp.v1.BaseStation` client that presents each vehicle's session token.
    pub async fn client(&self) -> Vehicles {
        Vehicles::new(self.raw_client().await)
    }

    /// A connected `agdrp.v1.BaseStation` client that presents no credential of its own.
    pub async fn raw_client(&self) -> BaseStationClient<Channel> {
        tokio::time::timeout(STEP, BaseStationClient::connect(self.url()))
            .await
            .expect("connected within 30 s")
            .expect("connected")
    }

    /// Signals shutdown without waiting (to watch what happens while it drains).
    pub fn begin_shutdown(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }

    /// Stops the server gracefully; it must return `Ok` within 30 s.
    pub async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        tokio::time::timeout(STEP, self.task)
            .await
            .expect("shut down within 30 s")
            .expect("the server task did not panic")
            .expect("the server returned Ok");
    }
}

/// The wall clock in ms since the Unix epoch (a report's `vehicle_time_ms`).
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("the clock is after 1970")
        .as_millis() as i64
}

/// Opens `id`'s grant stream.
pub async fn grants(c: &mut Vehicles, id: &str) -> Streaming<pb::Grant> {
    within(c.grants(pb::GrantsRequest {
        vehicle_id: id.into(),
    }))
    .await
    .expect("the grant stream opens")
    .into_inner()
}

/// The next grant on `s`.
pub async fn next_grant(s: &mut Streaming<pb::Grant>) -> pb::Grant {
    within(s.message())
        .await
        .expect("the grant stream is healthy")
        .expect("grant stream ended")
}
