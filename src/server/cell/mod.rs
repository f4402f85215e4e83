//! The live cell: the one owner of everything that happens in the base station's cell.
//!
//! [`CellHandle`] is a cheap, cloneable handle over a private `Arc<Inner>`: nothing outside
//! this module reaches into the cell's state ([`state`]). Each operation lives in its own file
//! — [`attach`], [`report`], [`next_hop`], [`detach`], [`tick`] (the slot), [`policy_swap`] —
//! and tells what it changed through the cell's one ordered stream of typed events
//! ([`events`]): persistence, the dashboard's trip statistics and frames, the `Clock` streams
//! and the metrics all subscribe to it, and nobody re-derives what the cell knows by polling.
//! Read-only queries for the REST API, the dashboard and `/metrics` are in [`read`]; the
//! metrics' observer and the scrape in [`tally`]; the trip statistics' observer in [`trips`].

pub mod admission;
pub mod attach;
pub mod detach;
pub mod events;
pub mod handover;
pub mod next_hop;
pub mod policy_swap;
pub mod read;
pub mod rehome;
pub mod report;
pub mod resume;
mod state;
pub mod tally;
pub mod tick;
pub mod trips;
pub mod watch;

pub use attach::Attached;
pub use events::{CellEvent, Denial, Durable, Observer, OnLost, Room};
pub use next_hop::Hop;
pub use report::{Accepted, Report, SNAP_AT_INTERSECTION_M};
pub use state::{Redirect, SlotGrant};
pub use trips::{TripStats, TripSummary, TripTally};

use super::config::{CellError, ServerConfig};
use super::metrics::Metrics;
use super::policy::LearnedWorker;
use crate::model::radio::GrantChecker;
use crate::model::{BsView, Network, Position};
use dashmap::DashMap;
use state::{Cell, VehicleEntry};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicI64, AtomicU64};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};

struct Inner {
    network: Network,
    cfg: ServerConfig,
    rbs: usize,
    vehicles: DashMap<String, VehicleEntry>,
    cell: Mutex<Cell>,
    sessions: AtomicU64,
    epoch: u128,
    metrics: Arc<Metrics>,
    trips: Arc<TripTally>,
    bus: events::Bus,
    /// The learned policy answering next hops, if any (the cell's router is its fallback).
    learned: RwLock<Option<Arc<LearnedWorker>>>,
    /// When the analytic router now in use was chosen (ms since the epoch).
    router_since_ms: AtomicI64,
    /// Serialises policy swaps.
    swapping: tokio::sync::Mutex<()>,
    /// The per-peer books of attaches.
    admission: admission::Admission,
    /// The network's fastest free-flow speed (m/s), which reports are held to.
    speed_limit_mps: f64,
    /// Trips the last run left open, by vehicle id, until resumed or expired (`resume`).
    suspended: DashMap<String, state::Suspended>,
    /// Suspended trips that can no longer be resumed, for the next sweep to end.
    expired: Mutex<Vec<(String, state::Suspended)>>,
    /// The city this cell is one of, if any (`server::cluster`).
    cluster: std::sync::OnceLock<crate::server::cluster::Cluster>,
}

/// A cloneable handle on the live cell.
#[derive(Clone)]
pub struct CellHandle(Arc<Inner>);

/// A handle that does not keep the cell alive (for tasks that must end with it).
#[derive(Clone)]
pub struct WeakCell(std::sync::Weak<Inner>);

impl WeakCell {
    pub fn upgrade(&self) -> Option<CellHandle> {
        self.0.upgrade().map(CellHandle)
    }
}

impl CellHandle {
    /// Builds the cell for `cfg` (unknown router/scheduler names, a router that needs the
    /// truth, or a broken scenario are configuration errors).
    pub fn new(cfg: ServerConfig) -> Result<Self, super::ServerError> {
        use super::ServerError::Config;
        cfg.validate()?;
        let sc = &cfg.scenario;
        let network = sc.build_network().map_err(|e| Config(e.to_string()))?;
        let params = sc.policy.router_params();
        let router = crate::policy::router_by_name(&cfg.router, &network, params)
            .map_err(|e| Config(e.to_string()))?;
        if router.needs_truth() {
            return Err(Config(format!(
                "router {:?} needs the true link state, which a server never has",
                cfg.router
            )));
        }
        let params = sc.policy.router_params();
        let scheduler = crate::policy::scheduler_with(&cfg.scheduler, sc.seed, params)
            .map_err(|e| Config(e.to_string()))?;
        let mut bs_cfg = sc.bs_config(sc.seed);
        bs_cfg.slot_s = cfg.slot_ms / 1000.0;
        let learned = match &cfg.policy {
            Some(path) => Some(Arc::new(super::policy::load_worker(path, &cfg, &network)?)),
            None => None,
        };
        let cell = Cell {
            bs: BsView::new(&network, bs_cfg),
            scheduler,
            router,
            checker: GrantChecker::default(),
            grants: Vec::new(),
            hops: Vec::new(),
            estimates: Arc::new(Vec::new()),
            decoder: Default::default(),
            encoder: crate::agent::learned::encoder_for(sc, &network),
            watch: watch::Watch::new(&network, cfg.slot_ms / 1000.0),
            recent: VecDeque::new(),
            streams: Vec::new(),
            unused: Vec::new(),
            reported: Vec::new(),
            ignored: Vec::new(),
            first_ignored: Vec::new(),
            granted_at: Vec::new(),
            unresponsive: Vec::new(),
            free: VecDeque::new(),
            started: false,
            closed: false,
            remote: None,
        };
        let roads: Vec<String> = (0..network.num_roads())
            .map(|r| {
                network
                    .road_name(crate::model::RoadId::from_index(r))
                    .to_owned()
            })
            .collect();
        let policy_name = learned
            .as_ref()
            .map_or_else(|| cell.router.name().to_owned(), |w| w.info.name.clone());
        let metrics = Arc::new(Metrics::new(&roads, &policy_name));
        let trips = Arc::new(TripTally::default());
        let observers: Vec<Arc<dyn Observer>> = vec![metrics.clone(), trips.clone()];
        let bus = events::Bus::new(observers);
        let epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let speed_limit_mps = (0..network.num_links())
            .map(|l| network.link(crate::model::LinkId::from_index(l)))
            .filter(|l| l.free_flow_s > 0.0)
            .map(|l| l.length_m / l.free_flow_s)
            .fold(0.0, f64::max);
        Ok(CellHandle(Arc::new(Inner {
            admission: admission::Admission::default(),
            speed_limit_mps,
            rbs: sc.radio.rbs,
            network,
            cfg,
            vehicles: DashMap::new(),
            suspended: DashMap::new(),
            expired: Mutex::new(Vec::new()),
            cluster: std::sync::OnceLock::new(),
            cell: Mutex::new(cell),
            sessions: AtomicU64::new(0),
            epoch,
            metrics,
            trips,
            bus,
            learned: RwLock::new(learned),
            router_since_ms: AtomicI64::new(crate::api::now_ms()),
            swapping: tokio::sync::Mutex::new(()),
        })))
    }

    /// Makes this cell one of a city: it plans with the other cells' estimates from `feed`
    /// from its next slot on. Once only (a second call changes nothing and says so).
    pub fn join_cluster(
        &self,
        cluster: crate::server::cluster::Cluster,
        feed: crate::server::cluster::remote::RemoteFeed,
    ) -> Result<(), CellError> {
        if self.0.cluster.set(cluster).is_err() {
            return Err(CellError::FailedPrecondition(
                "the cell has joined a city already".into(),
            ));
        }
        self.cell()?.remote = Some(feed);
        Ok(())
    }

    /// The city this cell is one of, if any.
    pub fn cluster(&self) -> Option<&crate::server::cluster::Cluster> {
        self.0.cluster.get()
    }

    pub fn network(&self) -> &Network {
        &self.0.network
    }
    pub fn config(&self) -> &ServerConfig {
        &self.0.cfg
    }
    /// The cell's Prometheus metrics: its only counters, moved by its events.
    pub fn metrics(&self) -> &Metrics {
        &self.0.metrics
    }
    /// The trips that ended in the cell (the dashboard's and `/api/v1/summary`'s figures).
    pub fn trips(&self) -> TripStats {
        self.0.trips.stats()
    }
    /// RBs per slot.
    pub fn rbs(&self) -> usize {
        self.0.rbs
    }
    /// Vehicles attached now.
    pub fn attached(&self) -> usize {
        self.0.vehicles.len()
    }
    /// A handle that does not keep the cell alive.
    pub fn downgrade(&self) -> WeakCell {
        WeakCell(Arc::downgrade(&self.0))
    }

    fn cell(&self) -> Result<MutexGuard<'_, Cell>, CellError> {
        self.0
            .cell
            .lock()
            .map_err(|_| CellError::Internal("cell state poisoned by an earlier panic".into()))
    }

    /// The current slot.
    pub fn slot(&self) -> Result<u64, CellError> {
        Ok(self.cell()?.bs.slot())
    }

    /// Waits for room for one durable event (see [`events`]); at once without a database.
    /// Only for the server's own work: a vehicle's call takes room with [`Self::room_for`].
    pub async fn reserve(&self) -> Room {
        self.0.bus.reserve().await
    }

    /// Room for the record of a call by `method` that may start or end a trip, taken without
    /// waiting; a full queue refuses the call before it changes anything (UNAVAILABLE,
    /// counted as `store_behind`).
    pub(super) fn room_for(&self, method: &'static str) -> Result<Room, CellError> {
        self.0.bus.try_reserve().map_err(|events::QueueFull| {
            self.deny(
                method,
                Denial::StoreBehind,
                "the database is behind: the call's record has no room yet; retry shortly".into(),
            )
        })
    }

    /// Room if there is some now, else none (the event will be counted lost if emitted).
    pub(super) fn room_if_any(&self) -> Room {
        self.0.bus.try_reserve().unwrap_or_default()
    }

    /// Under `--durability commit`, asks `room` to tell when the trip start or end it is about
    /// to carry commits (called by the path that emits it, so no other event is acknowledged).
    pub(super) fn commit_ack(&self, room: &mut Room) {
        if self.0.cfg.durability.mode == crate::server::durability::Durability::Commit {
            room.want_ack();
        }
    }

    /// Waits, within the commit timeout, for the commit `room` was asked to tell (at once when
    /// it was not).
    pub(super) async fn committed(&self, room: &mut Room) -> Result<(), CellError> {
        let Some(ack) = room.take_committed() else {
            return Ok(());
        };
        let within = self.0.cfg.durability.commit_timeout;
        match tokio::time::timeout(within, ack).await {
            Ok(Ok(Ok(()))) => Ok(()),
            Ok(Ok(Err(e))) => Err(CellError::StoreBehind(format!(
                "the call's record was not committed: {e}; retry"
            ))),
            Ok(Err(_)) => Err(CellError::StoreBehind(
                "the call's record was not committed (the database writer stopped); retry".into(),
            )),
            Err(_) => Err(CellError::StoreBehind(format!(
                "the call's record was not committed within {within:?}; retry"
            ))),
        }
    }

    fn emit(&self, room: &mut Room, event: CellEvent) {
        self.0.bus.emit(room, event);
    }

    /// Tells a refused call and returns its error (the status follows the reason).
    fn deny(&self, method: &'static str, reason: Denial, words: String) -> CellError {
        self.emit(
            &mut Room::default(),
            CellEvent::CallRefused { method, reason },
        );
        match reason {
            Denial::MissingToken => CellError::Unauthenticated(words),
            Denial::WrongToken | Denial::Certificate => CellError::PermissionDenied(words),
            Denial::Admission(_) => CellError::ResourceExhausted(words),
            Denial::StoreBehind => CellError::StoreBehind(words),
        }
    }

    /// Refuses a call without a token before anything is looked up (so an unknown vehicle
    /// answers UNAUTHENTICATED too, and a missing credential is never NOT_FOUND).
    fn credentialed(
        &self,
        method: &'static str,
        caller: &crate::server::identity::Caller,
    ) -> Result<(), CellError> {
        if caller.token.is_some() {
            return Ok(());
        }
        Err(self.deny(
            method,
            Denial::MissingToken,
            "vehicle calls need `authorization: Bearer <session token>` (from Attach)".into(),
        ))
    }

    /// Checks that `caller` speaks for the attachment `e` (its certificate names the vehicle
    /// and it presents the session's token); a refusal is told and changes nothing.
    fn authorize(
        &self,
        method: &'static str,
        e: &VehicleEntry,
        caller: &crate::server::identity::Caller,
    ) -> Result<(), CellError> {
        if !caller.may_speak_for(&e.id) {
            return Err(self.deny(
                method,
                Denial::Certificate,
                format!("the client certificate does not name vehicle {:?}", e.id),
            ));
        }
        match &caller.token {
            None => Err(self.deny(
                method,
                Denial::MissingToken,
                "vehicle calls need `authorization: Bearer <session token>` (from Attach)".into(),
            )),
            Some(t) if t.matches(&e.token) => match &e.handing {
                // Its own credential, but another cell is taking it over.
                Some((to, addr)) => Err(CellError::FailedPrecondition(format!(
                    "vehicle {:?} is being handed over to cell {to} at {addr}: Resume there with the handover token of its grants stream",
                    e.id
                ))),
                None => Ok(()),
            },
            Some(_) => Err(self.deny(
                method,
                Denial::WrongToken,
                format!(
                    "the session token is not that of vehicle {:?}'s current session",
                    e.id
                ),
            )),
        }
    }

    /// The durable subscriber's queue (persistence), `lost` told of each event that found it
    /// full; its first event is the policy in use. None if it is taken already.
    pub fn subscribe_durable(
        &self,
        capacity: usize,
        lost: events::OnLost,
    ) -> Option<tokio::sync::mpsc::Receiver<events::Durable>> {
        let rx = self.0.bus.subscribe_durable(capacity, lost)?;
        let loaded = CellEvent::PolicyLoaded(self.policy_version());
        self.emit(&mut Room::default(), loaded);
        Some(rx)
    }

    /// The slots' ends, for live subscribers (None once closed).
    pub fn subscribe_slots(&self) -> Option<tokio::sync::broadcast::Receiver<events::SlotEnded>> {
        self.0.bus.subscribe_slots()
    }

    /// Whether a durable subscriber (the database) hears the cell.
    pub fn is_persisted(&self) -> bool {
        self.0.bus.has_durable()
    }

    /// Closes the durable queue (after [`CellHandle::end_open_trips`]): persistence writes
    /// what it holds and ends.
    pub fn close_durable(&self) {
        self.0.bus.close_durable();
    }

    /// Whether the cell has closed (shutdown has begun).
    pub fn is_closed(&self) -> bool {
        self.cell().map(|c| c.closed).unwrap_or(true)
    }

    /// Refuses new work and ends every grant stream and live subscription (shutdown).
    pub fn close(&self) {
        if let Ok(mut c) = self.cell() {
            c.closed = true;
            c.streams.iter_mut().for_each(|s| *s = None);
        }
        self.0.bus.close_live();
    }
}

/// How a position reads in a refusal.
pub(super) fn describe(net: &Network, p: Position) -> String {
    match p {
        Position::At(m) => format!("at intersection {:?}", net.intersection(m).name),
        Position::On { link, offset_m } => format!(
            "on link {:?} at {offset_m} m",
            crate::api::convert::link_name(net, link)
        ),
    }
}
