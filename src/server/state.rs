//! The live cell: attached vehicles, the BS's knowledge, the slot clock's grants.
//!
//! [`CellHandle`] is a cheap, cloneable handle over `Arc<Inner>`. Vehicles live in a
//! `DashMap<String, VehicleEntry>`; everything the model owns — the [`BsView`], the scheduler and
//! router, the grants of the last few slots and each vehicle's grant stream — sits in one
//! [`Cell`] behind a `std::sync::Mutex`, held only for short synchronous sections and never
//! across an `.await`. Lock order is always vehicle entry → cell (the slot tick takes only the
//! cell), so no two operations can deadlock.
//!
//! Per slot ([`CellHandle::tick`]): the BS moves to the next slot, the scheduler grants RBs
//! (checked against C1/C2), the grants are recorded so reports can be checked against them, and
//! pushed to the vehicles' streams. Reports and next hops are in [`super::ops`].

use super::config::{CellError, ServerConfig};
use super::policy::LearnedWorker;
use crate::model::radio::GrantChecker;
use crate::model::{BsView, Grant, IntersectionId, LinkEstimate, Network, Position, VehicleId};
use crate::policy::decode::SlotDecoder;
use crate::policy::encoding::Encoder;
use crate::policy::{NextHop, Observation, Router, Scheduler};
use crate::store::{TripEnd, TripOutcome};
use dashmap::mapref::entry::Entry;
use dashmap::DashMap;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};
use std::time::Instant;
use tokio::sync::mpsc;

/// One grant as the vehicle's stream carries it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlotGrant {
    pub slot: u64,
    pub rb: u32,
    /// The vehicle's AoI at that slot.
    pub aoi_slots: u64,
}

/// What the server keeps per attached vehicle (the model keeps the rest, by `index`).
#[derive(Clone, Debug)]
pub struct VehicleEntry {
    pub index: VehicleId,
    pub destination: IntersectionId,
    /// The attachment's session id (the trip's key in the database).
    pub session: String,
    /// The slot it attached in (its trip's travel time counts from here).
    pub attached_slot: u64,
    /// Next hops answered on this trip.
    pub hops: u32,
    pub last_seq: Option<u64>,
    pub last_heard: Instant,
}

/// A grant slot of the last few slots: who holds each RB and whether it was reported on.
pub(super) type GrantRow = Vec<(Option<VehicleId>, bool)>;

/// Everything behind the cell mutex.
pub(super) struct Cell {
    pub bs: BsView,
    pub scheduler: Box<dyn Scheduler>,
    pub router: Box<dyn Router>,
    pub checker: GrantChecker,
    pub grants: Vec<Grant>,
    pub hops: Vec<NextHop>,
    /// The BS link estimates of the current slot (refreshed by every tick).
    pub estimates: Vec<LinkEstimate>,
    /// Next-hop decoding on `estimates` (begun by every refresh): a learned policy's residual
    /// costs and the T̂ rest-of-route estimate, one Dijkstra per destination and slot.
    pub decoder: SlotDecoder,
    /// Encodes a decision for a learned policy (refreshed with `estimates` every tick).
    pub encoder: Encoder,
    /// Grants of slots `current − grace ..= current`, oldest first.
    pub recent: VecDeque<(u64, GrantRow)>,
    /// Each vehicle index's grant stream, if it has one open.
    pub streams: Vec<Option<mpsc::Sender<SlotGrant>>>,
    /// Records of departed vehicles and the slot they left, oldest first (reused by attach).
    pub free: VecDeque<(VehicleId, u64)>,
    pub started: bool,
    pub closed: bool,
}

impl Cell {
    /// Takes the BS's link estimates for the slot and resets everything derived from them.
    pub fn refresh_estimates(&mut self, net: &Network) {
        self.bs.estimate_all(net, &mut self.estimates);
        self.encoder.refresh_from(&self.estimates);
        let slot_s = self.bs.config().slot_s;
        self.decoder.begin_slot(net, &self.estimates, slot_s);
    }
}

/// Counters, readable at any time (`/metrics` exports them through [`super::metrics`]).
#[derive(Debug, Default)]
pub struct Counters {
    pub slots: AtomicU64,
    pub slot_overruns: AtomicU64,
    pub grants: AtomicU64,
    pub grants_dropped: AtomicU64,
    pub grant_errors: AtomicU64,
    pub reports_accepted: AtomicU64,
    pub reports_refused: AtomicU64,
    pub next_hops: AtomicU64,
    pub arrived: AtomicU64,
    pub detached_silent: AtomicU64,
}

pub(super) struct Inner {
    pub network: Network,
    pub cfg: ServerConfig,
    pub rbs: usize,
    pub vehicles: DashMap<String, VehicleEntry>,
    pub cell: Mutex<Cell>,
    pub counters: Counters,
    pub sessions: AtomicU64,
    pub epoch: u128,
    pub metrics: super::metrics::Metrics,
    /// The learned policy answering next hops, if any (the cell's router is its fallback).
    pub learned: RwLock<Option<Arc<LearnedWorker>>>,
    /// When the analytic router now in use was chosen (ms since the epoch).
    pub router_since_ms: AtomicI64,
    /// Serialises policy swaps.
    pub swapping: tokio::sync::Mutex<()>,
    /// The slot clock's ticks (`Clock` streams subscribe; laggards skip ahead).
    pub clock: tokio::sync::broadcast::Sender<SlotTick>,
    /// Turns true when shutdown begins (ends the `Clock` streams).
    pub closing: tokio::sync::watch::Sender<bool>,
    /// The database and its writer, once `run_cell` has opened them.
    pub persist: std::sync::OnceLock<super::persist::Persist>,
}

/// One tick of the slot clock as the `Clock` stream carries it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SlotTick {
    pub slot: u64,
    pub grants: u32,
}

/// A cloneable handle on the live cell.
#[derive(Clone)]
pub struct CellHandle(pub(super) Arc<Inner>);

/// The answer to an attach.
#[derive(Clone, Debug, PartialEq)]
pub struct Attached {
    pub session_id: String,
    pub vehicle_index: u32,
    pub current_slot: u64,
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
        let scheduler = crate::policy::scheduler_by_name(&cfg.scheduler, sc.seed)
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
            estimates: Vec::new(),
            decoder: SlotDecoder::default(),
            encoder: crate::agent::learned::encoder_for(sc, &network),
            recent: VecDeque::new(),
            streams: Vec::new(),
            free: VecDeque::new(),
            started: false,
            closed: false,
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
        let metrics = super::metrics::Metrics::new(&roads, &policy_name);
        let epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        Ok(CellHandle(Arc::new(Inner {
            rbs: sc.radio.rbs,
            network,
            cfg,
            vehicles: DashMap::new(),
            cell: Mutex::new(cell),
            counters: Counters::default(),
            sessions: AtomicU64::new(0),
            epoch,
            metrics,
            learned: RwLock::new(learned),
            router_since_ms: AtomicI64::new(super::policy::now_ms()),
            swapping: tokio::sync::Mutex::new(()),
            clock: tokio::sync::broadcast::channel(1024).0,
            closing: tokio::sync::watch::channel(false).0,
            persist: std::sync::OnceLock::new(),
        })))
    }

    pub fn network(&self) -> &Network {
        &self.0.network
    }
    pub fn config(&self) -> &ServerConfig {
        &self.0.cfg
    }
    pub fn counters(&self) -> &Counters {
        &self.0.counters
    }
    /// The cell's Prometheus metrics.
    pub fn metrics(&self) -> &super::metrics::Metrics {
        &self.0.metrics
    }
    /// Vehicles attached now.
    pub fn attached(&self) -> usize {
        self.0.vehicles.len()
    }

    pub(super) fn cell(&self) -> Result<MutexGuard<'_, Cell>, CellError> {
        self.0
            .cell
            .lock()
            .map_err(|_| CellError::Internal("cell state poisoned by an earlier panic".into()))
    }

    /// The current slot.
    pub fn slot(&self) -> Result<u64, CellError> {
        Ok(self.cell()?.bs.slot())
    }

    /// Attaches `id` standing at `origin`, bound for `destination`.
    pub fn attach(&self, id: &str, origin: &str, destination: &str) -> Result<Attached, CellError> {
        use crate::api::convert::{intersection, vehicle_id, FieldError};
        let net = &self.0.network;
        let id = vehicle_id("vehicle_id", id)?;
        let origin = intersection(net, "origin", origin)?;
        let destination = intersection(net, "destination", destination)?;
        if origin == destination {
            return Err(FieldError::new("destination", "must differ from origin").into());
        }
        match self.0.vehicles.entry(id.to_owned()) {
            Entry::Occupied(_) => Err(CellError::AlreadyExists(id.to_owned())),
            Entry::Vacant(slot) => {
                let (index, current_slot) = {
                    let mut c = self.cell()?;
                    if c.closed {
                        return Err(CellError::Unavailable);
                    }
                    let a0 = self.0.cfg.scenario.fleet.initial_aoi_slots;
                    let now = c.bs.slot();
                    // Reuse a departed vehicle's record once its grants can no longer be
                    // reported on (older than the grace), so the tables stay the fleet's size.
                    let quarantine = self.0.cfg.grant_grace_slots + 2;
                    let reusable = c
                        .free
                        .front()
                        .is_some_and(|&(_, freed)| freed + quarantine <= now);
                    let index = match reusable.then(|| c.free.pop_front()).flatten() {
                        Some((v, _)) if c.bs.reattach(v, origin, destination, a0) => {
                            c.streams[v.index()] = None;
                            v
                        }
                        _ => {
                            c.streams.push(None);
                            c.bs.attach(origin, destination, a0)
                        }
                    };
                    (index, now)
                };
                let n = self.0.sessions.fetch_add(1, Relaxed);
                let session = format!("{:x}-{n}", self.0.epoch);
                slot.insert(VehicleEntry {
                    index,
                    destination,
                    session: session.clone(),
                    attached_slot: current_slot,
                    hops: 0,
                    last_seq: None,
                    last_heard: Instant::now(),
                });
                Ok(Attached {
                    session_id: session,
                    vehicle_index: index.0,
                    current_slot,
                })
            }
        }
    }

    /// Opens `id`'s grant stream (replacing an earlier one, which ends).
    pub fn subscribe(&self, id: &str) -> Result<mpsc::Receiver<SlotGrant>, CellError> {
        let index = self.touch(id)?;
        let mut c = self.cell()?;
        if c.closed {
            return Err(CellError::Unavailable);
        }
        if !c.bs.vehicle(index).active {
            return Err(CellError::NotFound(id.to_owned()));
        }
        let (tx, rx) = mpsc::channel(self.0.cfg.grant_buffer);
        c.streams[index.index()] = Some(tx);
        Ok(rx)
    }

    /// Marks `id` as heard from now; returns its index.
    pub(super) fn touch(&self, id: &str) -> Result<VehicleId, CellError> {
        let mut e = self
            .0
            .vehicles
            .get_mut(id)
            .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        e.last_heard = Instant::now();
        Ok(e.index)
    }

    /// Detaches `id` on request; returns the end of its trip.
    pub fn detach(&self, id: &str) -> Result<TripEnd, CellError> {
        let (_, e) = self
            .0
            .vehicles
            .remove(id)
            .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        let slot = self.detach_index(e.index)?;
        Ok(self.trip_end(&e, TripOutcome::Detached, slot, super::persist::now_ms()))
    }

    /// Detaches `id` if it is still the attachment with model index `index`, as `outcome`;
    /// returns the end of its trip.
    pub(super) fn detach_if(
        &self,
        id: &str,
        index: VehicleId,
        outcome: TripOutcome,
    ) -> Result<Option<TripEnd>, CellError> {
        match self.0.vehicles.remove_if(id, |_, e| e.index == index) {
            Some((_, e)) => {
                let slot = self.detach_index(index)?;
                Ok(Some(self.trip_end(
                    &e,
                    outcome,
                    slot,
                    super::persist::now_ms(),
                )))
            }
            None => Ok(None),
        }
    }

    /// Removes `index` from the model; returns the slot it left in.
    fn detach_index(&self, index: VehicleId) -> Result<u64, CellError> {
        let mut c = self.cell()?;
        if c.bs.vehicle(index).active {
            c.bs.detach(index);
            let now = c.bs.slot();
            c.free.push_back((index, now));
        }
        c.streams[index.index()] = None;
        Ok(c.bs.slot())
    }

    /// Detaches every vehicle silent for longer than the configured timeout; returns the ends
    /// of their trips.
    pub fn sweep_silent(&self, now: Instant) -> Vec<TripEnd> {
        let limit = self.0.cfg.silence_timeout;
        let silent: Vec<(String, VehicleId)> = self
            .0
            .vehicles
            .iter()
            .filter(|e| now.saturating_duration_since(e.last_heard) > limit)
            .map(|e| (e.key().clone(), e.index))
            .collect();
        let mut ended = Vec::new();
        for (id, index) in &silent {
            // Re-check under the entry: it may have been heard from since.
            let removed = self.0.vehicles.remove_if(id, |_, e| {
                e.index == *index && now.saturating_duration_since(e.last_heard) > limit
            });
            if let Some((_, e)) = removed {
                if let Ok(slot) = self.detach_index(*index) {
                    self.0.counters.detached_silent.fetch_add(1, Relaxed);
                    tracing::info!(vehicle = %id, "detached after silence");
                    ended.push(self.trip_end(
                        &e,
                        TripOutcome::Silent,
                        slot,
                        super::persist::now_ms(),
                    ));
                }
            }
        }
        ended
    }

    /// Runs one slot: advance the BS (after the first), grant RBs, record and push the grants.
    pub fn tick(&self) -> Result<u64, CellError> {
        let inner = &*self.0;
        let mut guard = self.cell()?;
        let c = &mut *guard;
        if c.started {
            c.bs.advance();
        }
        c.started = true;
        let slot = c.bs.slot();
        c.refresh_estimates(&inner.network);
        c.grants.clear();
        let obs = Observation {
            network: &inner.network,
            bs: &c.bs,
            rbs: inner.rbs,
            decisions: &[],
            truth: None,
            estimates: Some(&c.estimates),
        };
        c.scheduler.schedule(&obs, &mut c.grants);
        let bs = &c.bs;
        if let Err(e) = c
            .checker
            .check(&c.grants, inner.rbs, bs.vehicles().len(), |v| {
                bs.vehicle(v).active
            })
        {
            inner.counters.grant_errors.fetch_add(1, Relaxed);
            tracing::error!(slot, error = %e, "scheduler broke C1/C2; no grants this slot");
            c.grants.clear();
        }
        let mut row = if c.recent.len() as u64 > inner.cfg.grant_grace_slots {
            c.recent.pop_front().map(|(_, r)| r).unwrap_or_default()
        } else {
            Vec::new()
        };
        row.clear();
        row.resize(inner.rbs, (None, false));
        // Grants go out after the lock is released: reports and next hops wait only for the
        // scheduling, not for waking thousands of streams.
        let mut outbox = Vec::with_capacity(c.grants.len());
        for g in &c.grants {
            row[g.rb.index()] = (Some(g.vehicle), false);
            if let Some(tx) = &c.streams[g.vehicle.index()] {
                let msg = SlotGrant {
                    slot,
                    rb: g.rb.0,
                    aoi_slots: c.bs.aoi(g.vehicle),
                };
                outbox.push((g.vehicle, tx.clone(), msg));
            }
        }
        c.recent.push_back((slot, row));
        let granted = c.grants.len();
        drop(guard);
        let mut closed = Vec::new();
        for (v, tx, msg) in outbox {
            match tx.try_send(msg) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    inner.counters.grants_dropped.fetch_add(1, Relaxed);
                }
                Err(mpsc::error::TrySendError::Closed(_)) => closed.push(v),
            }
        }
        if !closed.is_empty() {
            let mut c = self.cell()?;
            for v in closed {
                // Only if it is still that closed stream (not one opened since).
                if c.streams[v.index()].as_ref().is_some_and(|s| s.is_closed()) {
                    c.streams[v.index()] = None;
                }
            }
        }
        // No subscriber is not an error.
        let _ = inner.clock.send(SlotTick {
            slot,
            grants: granted as u32,
        });
        inner.counters.slots.fetch_add(1, Relaxed);
        inner.counters.grants.fetch_add(granted as u64, Relaxed);
        inner
            .metrics
            .rb_utilisation
            .set(granted as f64 / inner.rbs.max(1) as f64);
        Ok(slot)
    }

    /// Subscribes to the slot clock.
    pub fn clock(&self) -> tokio::sync::broadcast::Receiver<SlotTick> {
        self.0.clock.subscribe()
    }

    /// Resolves (`wait_for(|c| *c)`) once shutdown has begun.
    pub fn closing(&self) -> tokio::sync::watch::Receiver<bool> {
        self.0.closing.subscribe()
    }

    /// Refuses new work and ends every grant and clock stream (shutdown).
    pub fn close(&self) {
        self.0.closing.send_replace(true);
        if let Ok(mut c) = self.cell() {
            c.closed = true;
            c.streams.iter_mut().for_each(|s| *s = None);
        }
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
