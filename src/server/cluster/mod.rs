//! One cell of a city: road estimates and liveness shared with the other cells over NATS
//! JetStream.
//!
//! `agdrp serve --cell ID --nats URL --cells PLAN` runs one cell of a [`CellPlan`]. Its live
//! cell schedules its own RBs and keeps its own vehicles, as a single-cell server does; this
//! module connects it to the others through two JetStream key-value buckets — no home-made
//! membership or replication:
//!
//! - `{name}_estimates`: each slot, one batch of the cell's own links' estimates and AoI under
//!   key `cell-{id}` ([`codec`]). Every cell watches the bucket and plans next hops over the
//!   whole city with the others' newest batches, aged by how long they took ([`remote`]).
//! - `{name}_cells`: a [`peers::Heartbeat`] under `cell-{id}` every heartbeat interval; the
//!   bucket's TTL removes what is not renewed, and a cell whose heartbeat is older than the
//!   TTL is dead to the others ([`peers`]).
//!
//! The tasks ([`tasks`]) hear the cell's slots from its event stream and never hold it up: a
//! put that fails or is slow is counted and superseded by the next. NATS going away leaves
//! the cell routing on what it has (the remote roads' ages grow); async-nats reconnects and
//! the tasks re-open the buckets. The design, the wire format and the arithmetic for a
//! 1,000-cell city are in docs/CLUSTER.md.

pub mod codec;
pub mod metrics;
pub mod peers;
pub mod remote;
pub mod sessions;
mod tasks;

use crate::model::cells::CellPlan;
use crate::server::CellHandle;
use peers::Peers;
use remote::{RemoteFeed, RemoteRoads};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::watch;

/// How one cell joins its city.
#[derive(Clone, Debug)]
pub struct ClusterConfig {
    /// The NATS server(s), e.g. `nats://127.0.0.1:4222`.
    pub url: String,
    /// The bucket prefix (one NATS can carry several cities).
    pub name: String,
    /// This cell's id in the plan.
    pub cell: u32,
    pub plan: Arc<CellPlan>,
    /// A cell is dead to the others once its heartbeat is this old (the bucket's TTL).
    pub ttl: Duration,
    /// How often the cell renews its heartbeat (below `ttl`).
    pub heartbeat: Duration,
    /// The gRPC address its vehicles reach it at, as told to the others.
    pub advertise_grpc: String,
    pub advertise_http: Option<String>,
    /// How long a handover waits for its target to take the vehicle (zero: no handovers).
    pub handover_timeout: Duration,
}

/// Why the multi-cell mode could not start.
#[derive(Debug, Error)]
pub enum ClusterError {
    #[error("cell {cell} is not in the plan's {cells} cells")]
    NoSuchCell { cell: u32, cells: usize },
    #[error("--cluster-name {0:?}: use 1-32 of A-Z a-z 0-9 _ -")]
    BadName(String),
    #[error("heartbeat {heartbeat:?} must be shorter than the TTL {ttl:?}")]
    Heartbeat { heartbeat: Duration, ttl: Duration },
    #[error("cluster metrics")]
    Metrics(#[from] prometheus::Error),
}

/// One cell as `/api/v1/cells` shows it.
#[derive(Clone, Debug, Serialize, utoipa::ToSchema)]
pub struct CellView {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub rbs: usize,
    pub roads: usize,
    /// This server is this cell.
    pub this: bool,
    /// Its heartbeat is fresh (always true for this cell).
    pub alive: bool,
    /// Seconds since its last heartbeat (null: never heard).
    pub heard_s_ago: Option<f64>,
    pub grpc: Option<String>,
    pub vehicles: Option<usize>,
    /// Vehicles it handed in and out so far (null: never heard); this cell's own count.
    pub handovers: Option<u64>,
    /// Published → received of its newest estimate batch (null: none yet, or this cell).
    pub estimate_lag_s: Option<f64>,
}

struct Inner {
    cfg: ClusterConfig,
    peers: Peers,
    remote: watch::Sender<Arc<RemoteRoads>>,
    metrics: metrics::ClusterMetrics,
    started_unix_ms: i64,
    /// When this cell's cluster side began (a cell younger than the TTL calls nobody dead).
    started: Instant,
    /// The sessions bucket while it is open (handovers need it; none while NATS is away).
    sessions: std::sync::RwLock<Option<async_nats::jetstream::kv::Store>>,
}

/// A handle on the cell's cluster tasks and what they know.
#[derive(Clone)]
pub struct Cluster(Arc<Inner>);

impl Cluster {
    /// Checks `cfg` and registers the metrics in the cell's registry; returns the handle and
    /// the feed the cell plans with.
    pub fn new(cfg: ClusterConfig, cell: &CellHandle) -> Result<(Self, RemoteFeed), ClusterError> {
        let n = cfg.plan.len();
        if cfg.plan.cell(cfg.cell).is_none() {
            return Err(ClusterError::NoSuchCell {
                cell: cfg.cell,
                cells: n,
            });
        }
        let ok = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
        if cfg.name.is_empty() || cfg.name.len() > 32 || !cfg.name.chars().all(ok) {
            return Err(ClusterError::BadName(cfg.name));
        }
        if cfg.heartbeat >= cfg.ttl || cfg.heartbeat.is_zero() {
            return Err(ClusterError::Heartbeat {
                heartbeat: cfg.heartbeat,
                ttl: cfg.ttl,
            });
        }
        let metrics = metrics::ClusterMetrics::register(cell.metrics().registry())?;
        metrics.precreate(n, cfg.cell);
        let (tx, rx) = watch::channel(Arc::new(RemoteRoads {
            by_cell: vec![None; n],
            lag_s: vec![None; n],
        }));
        let feed = RemoteFeed::new(cfg.cell, rx);
        let inner = Inner {
            peers: Peers::new(n, cfg.ttl),
            cfg,
            remote: tx,
            metrics,
            started_unix_ms: remote::unix_ms(),
            started: Instant::now(),
            sessions: std::sync::RwLock::new(None),
        };
        Ok((Cluster(Arc::new(inner)), feed))
    }

    pub fn config(&self) -> &ClusterConfig {
        &self.0.cfg
    }

    /// The sessions bucket, if it is open now.
    pub fn sessions(&self) -> Option<async_nats::jetstream::kv::Store> {
        self.0.sessions.read().ok().and_then(|s| s.clone())
    }

    fn set_sessions(&self, store: Option<async_nats::jetstream::kv::Store>) {
        if let Ok(mut s) = self.0.sessions.write() {
            *s = store;
        }
    }

    /// Where a vehicle sent onto `link` must be handed over to: the link's owner when that
    /// is another cell, alive, whose address is known, and handovers are on (and the
    /// sessions bucket is open). None: this cell keeps the vehicle.
    pub fn handover_target(&self, link: crate::model::LinkId) -> Option<(u32, String)> {
        let cfg = &self.0.cfg;
        let to = cfg.plan.owner(link);
        if to == cfg.cell || cfg.handover_timeout.is_zero() {
            return None;
        }
        if !self.0.peers.alive(to, Instant::now()) || self.sessions().is_none() {
            return None;
        }
        self.0.peers.get(to).map(|p| (to, p.beat.grpc))
    }

    /// Whether cell `id` is dead to this one: not heard for the liveness TTL (or gone), and
    /// this cell has been up for the TTL itself (one that just started has not heard the
    /// others yet). This cell is never dead to itself.
    pub fn is_dead(&self, id: u32) -> bool {
        let now = Instant::now();
        id != self.0.cfg.cell
            && self.0.cfg.plan.cell(id).is_some()
            && !self.0.peers.alive(id, now)
            && now.saturating_duration_since(self.0.started) >= self.0.cfg.ttl
    }

    /// Every cell of the plan, with what this one knows of it.
    pub fn view(&self, vehicles_here: usize, handovers_here: u64) -> Vec<CellView> {
        let now = Instant::now();
        let counts = self.0.cfg.plan.road_counts();
        let roads = self.0.remote.borrow().clone();
        let own = self.0.cfg.cell;
        self.0
            .cfg
            .plan
            .cells()
            .iter()
            .map(|c| {
                let this = c.id == own;
                let p = self.0.peers.get(c.id);
                let lag = roads.lag_s.get(c.id as usize).copied().flatten();
                CellView {
                    id: c.id,
                    x_m: c.x_m,
                    y_m: c.y_m,
                    rbs: c.rbs,
                    roads: counts[c.id as usize],
                    this,
                    alive: this || self.0.peers.alive(c.id, now),
                    heard_s_ago: p
                        .as_ref()
                        .map(|p| now.saturating_duration_since(p.heard).as_secs_f64()),
                    grpc: if this {
                        Some(self.0.cfg.advertise_grpc.clone())
                    } else {
                        p.as_ref().map(|p| p.beat.grpc.clone())
                    },
                    vehicles: if this {
                        Some(vehicles_here)
                    } else {
                        p.as_ref().map(|p| p.beat.vehicles)
                    },
                    handovers: if this {
                        Some(handovers_here)
                    } else {
                        p.as_ref().map(|p| p.beat.handovers)
                    },
                    estimate_lag_s: lag,
                }
            })
            .collect()
    }

    /// Runs the cluster tasks until `stop`: connects (retrying), opens the buckets, publishes
    /// and watches; on the way out deletes this cell's heartbeat so the others know at once.
    pub async fn run(self, cell: CellHandle, stop: crate::server::shutdown::Listener) {
        tasks::run(self, cell, stop).await
    }
}
