//! Live updates for the dashboard: a producer task, a bounded broadcast, and `GET
//! /api/v1/events` (server-sent events).
//!
//! The producer ([`spawn`]) wakes every [`TRACK_PERIOD`] (or every slot, if slots are longer):
//! it follows the vehicles (new attachments, arrivals — see [`TripStats`]) and, every
//! [`FRAME_PERIOD`] while anyone listens, builds one [`Frame`] — the summary, per-link F̂, F̂/Ĉ,
//! T̂ and AoI, per-intersection vehicle counts, and at most [`MAX_DOTS`] vehicle dots (an even
//! sample when there are more) — serialises it once and publishes it on a
//! `tokio::sync::broadcast` of [`CHANNEL_FRAMES`] frames. Publishing never waits: a client
//! that falls behind loses the oldest frames (`Lagged`) and continues with the newest, so a
//! slow client never stalls the server or other clients.
//!
//! The producer holds the cell weakly and ends when the cell is closed (shutdown) or dropped;
//! its sender goes with it, so every event stream ends and the HTTP server can drain.

use super::state::CellHandle;
use super::views::{now_ms, xy, Summary};
use crate::model::routing::Dijkstra;
use crate::model::{IntersectionId, LinkEstimate, Position, VehicleId};
use axum::response::sse::{Event, KeepAlive, Sse};
use serde::Serialize;
use std::collections::{HashMap, VecDeque};
use std::convert::Infallible;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock, Weak};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use utoipa::ToSchema;

/// How often the producer follows the vehicles (at least once per slot when slots are longer).
pub const TRACK_PERIOD: Duration = Duration::from_millis(50);
/// How often a frame is published while anyone listens.
pub const FRAME_PERIOD: Duration = Duration::from_millis(250);
/// Most vehicle dots in one frame; beyond it an even sample is sent.
pub const MAX_DOTS: usize = 2000;
/// Frames the broadcast holds for slow clients before they skip ahead.
pub const CHANNEL_FRAMES: usize = 8;
/// Most event streams open at once (more are refused with 503).
pub const MAX_CLIENTS: usize = 256;
/// Latest arrivals the `recent_*` trip means cover.
pub const RECENT_TRIPS: usize = 100;

/// One frame of `GET /api/v1/events` (`event: frame`, the JSON in `data:`).
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Frame {
    /// Frame number since the server started (gaps: frames this client skipped).
    pub seq: u64,
    pub slot: u64,
    pub server_time_ms: i64,
    pub summary: Summary,
    pub links: LinkSeries,
    pub vehicles: Dots,
    /// Vehicles the BS places at each intersection (index as in `/api/v1/network`).
    pub intersection_vehicles: Vec<u32>,
}

/// Per-link values, indexed by link id (as in `/api/v1/network`).
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct LinkSeries {
    /// F̂: vehicles the BS places on the link.
    pub flow: Vec<f64>,
    /// F̂/Ĉ (0 where Ĉ is 0).
    pub congestion: Vec<f64>,
    /// T̂ (s), rounded to ms.
    pub travel_time_s: Vec<f64>,
    /// Link AoI: Σ AoI (slots) of the vehicles on it.
    pub aoi_sum_slots: Vec<f64>,
}

/// Vehicle dots at their last reported positions.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Dots {
    /// Vehicles attached.
    pub total: usize,
    /// True when `dots` is a sample (more than `MAX_DOTS` attached).
    pub sampled: bool,
    /// `[x_m, y_m, aoi_slots]` per shown vehicle (metres rounded to 0.1).
    pub dots: Vec<[f64; 3]>,
}

/// Trips the producer has seen end: attach slot from the first sighting (exact when the
/// vehicle had not reported yet, else within one [`TRACK_PERIOD`]), arrival slot from the
/// model (a vehicle that arrives last reported at its destination, in the slot before its age
/// counts from). The estimate is the T̂ shortest-path cost from origin to destination at the
/// first sighting. Vehicles detached elsewhere than their destination are not trips.
#[derive(Clone, Debug, Default)]
pub struct TripStats {
    arrivals: u64,
    sum_estimated_s: f64,
    sum_realised_s: f64,
    recent: VecDeque<(f64, f64)>,
}

impl TripStats {
    fn record(&mut self, estimated_s: f64, realised_s: f64) {
        self.arrivals += 1;
        self.sum_estimated_s += estimated_s;
        self.sum_realised_s += realised_s;
        if self.recent.len() == RECENT_TRIPS {
            self.recent.pop_front();
        }
        self.recent.push_back((estimated_s, realised_s));
    }

    /// The view in `/api/v1/summary`.
    pub fn summary(&self) -> super::views::TripSummary {
        let n = self.arrivals as f64;
        let r = self.recent.len() as f64;
        let mean = |s: f64, n: f64| (n > 0.0).then(|| s / n);
        super::views::TripSummary {
            arrivals: self.arrivals,
            mean_estimated_travel_time_s: mean(self.sum_estimated_s, n),
            mean_realised_travel_time_s: mean(self.sum_realised_s, n),
            recent: self.recent.len(),
            recent_mean_estimated_travel_time_s: mean(
                self.recent.iter().map(|t| t.0).sum::<f64>(),
                r,
            ),
            recent_mean_realised_travel_time_s: mean(
                self.recent.iter().map(|t| t.1).sum::<f64>(),
                r,
            ),
        }
    }
}

/// A serialised frame and when it was made.
type Stamped = (Instant, Arc<str>);

/// What the HTTP handlers share with the producer.
#[derive(Clone)]
pub struct Hub {
    sender: Arc<RwLock<Option<broadcast::WeakSender<Arc<str>>>>>,
    latest: Arc<RwLock<Option<Stamped>>>,
    trips: Arc<Mutex<TripStats>>,
    clients: Arc<AtomicUsize>,
    skipped: Arc<AtomicU64>,
}

impl Hub {
    fn new() -> Self {
        Hub {
            sender: Arc::new(RwLock::new(None)),
            latest: Arc::new(RwLock::new(None)),
            trips: Arc::new(Mutex::new(TripStats::default())),
            clients: Arc::new(AtomicUsize::new(0)),
            skipped: Arc::new(AtomicU64::new(0)),
        }
    }

    /// A copy of the trip statistics.
    pub fn trips(&self) -> TripStats {
        match self.trips.lock() {
            Ok(t) => t.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// Frames event streams have skipped because their client was slow.
    pub fn skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }

    fn subscribe(&self) -> Option<broadcast::Receiver<Arc<str>>> {
        let g = self.sender.read().ok()?;
        Some(g.as_ref()?.upgrade()?.subscribe())
    }

    /// The last frame, if it is recent (a new client gets it at once).
    fn latest(&self) -> Option<Arc<str>> {
        let g = self.latest.read().ok()?;
        let (at, f) = g.as_ref()?;
        (at.elapsed() < 2 * FRAME_PERIOD).then(|| f.clone())
    }
}

/// Starts the producer for `cell` (on the current tokio runtime; without one, events are
/// unavailable and trip statistics stay empty) and returns its hub.
pub fn spawn(cell: &CellHandle) -> Hub {
    let hub = Hub::new();
    let Ok(rt) = tokio::runtime::Handle::try_current() else {
        tracing::warn!("no tokio runtime: the dashboard's live events are off");
        return hub;
    };
    let (tx, _) = broadcast::channel(CHANNEL_FRAMES);
    if let Ok(mut g) = hub.sender.write() {
        *g = Some(tx.downgrade());
    }
    let weak = Arc::downgrade(&cell.0);
    rt.spawn(produce(weak, tx, hub.clone()));
    hub
}

/// A vehicle the producer follows.
struct Tracked {
    index: VehicleId,
    attach_slot: u64,
    estimated_s: f64,
}

struct Producer {
    tracked: Vec<Tracked>,
    seen: usize,
    last_slot: u64,
    estimates: Vec<LinkEstimate>,
    costs: Vec<f64>,
    sp: Dijkstra,
    seq: u64,
}

async fn produce(weak: Weak<super::state::Inner>, tx: broadcast::Sender<Arc<str>>, hub: Hub) {
    let period = {
        let Some(inner) = weak.upgrade() else { return };
        inner.cfg.slot_period().clamp(TRACK_PERIOD, FRAME_PERIOD)
    };
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut p = Producer {
        tracked: Vec::new(),
        seen: 0,
        last_slot: 0,
        estimates: Vec::new(),
        costs: Vec::new(),
        sp: Dijkstra::default(),
        seq: 0,
    };
    let mut last_frame: Option<tokio::time::Instant> = None;
    loop {
        tick.tick().await;
        let Some(inner) = weak.upgrade() else { break };
        let cell = CellHandle(inner);
        match p.track(&cell, &hub) {
            Ok(true) => {}
            Ok(false) => break, // closed: shutting down
            Err(e) => {
                tracing::error!(error = %e, "dashboard events stopped");
                break;
            }
        }
        let due = last_frame.is_none_or(|t| t.elapsed() + period / 2 >= FRAME_PERIOD);
        if due && tx.receiver_count() > 0 {
            last_frame = Some(tokio::time::Instant::now());
            match p.frame(&cell, &hub) {
                Ok(frame) => match serde_json::to_string(&frame) {
                    Ok(s) => {
                        let s: Arc<str> = s.into();
                        if let Ok(mut g) = hub.latest.write() {
                            *g = Some((Instant::now(), s.clone()));
                        }
                        // Never waits: slow receivers lag instead.
                        let _ = tx.send(s);
                    }
                    Err(e) => tracing::error!(error = %e, "could not encode a dashboard frame"),
                },
                Err(e) => tracing::warn!(error = %e, "no dashboard frame this time"),
            }
        }
    }
    if let Ok(mut g) = hub.latest.write() {
        *g = None;
    }
    tracing::debug!("dashboard event producer stopped");
}

impl Producer {
    /// Follows new and ended attachments; false once the cell is closed.
    fn track(&mut self, cell: &CellHandle, hub: &Hub) -> Result<bool, super::CellError> {
        let net = cell.network();
        let a0 = cell.config().scenario.fleet.initial_aoi_slots;
        let slot_s = cell.config().slot_ms / 1000.0;
        let mut fresh: Vec<(VehicleId, IntersectionId, IntersectionId)> = Vec::new();
        let mut ended: Vec<(f64, f64)> = Vec::new();
        {
            let c = cell.cell()?;
            if c.closed {
                return Ok(false);
            }
            let slot = c.bs.slot();
            let all = c.bs.vehicles();
            for (i, v) in all.iter().enumerate().skip(self.seen) {
                let index = VehicleId::from_index(i);
                // Not reported yet: the attach slot is exact. Else it lies since the last look.
                let unreported = v.reported == Position::At(v.origin)
                    && v.since + a0 as i64 >= self.last_slot as i64
                    && v.since + a0 as i64 <= slot as i64;
                let attach_slot = if unreported {
                    (v.since + a0 as i64) as u64
                } else {
                    (self.last_slot + slot).div_ceil(2)
                };
                self.tracked.push(Tracked {
                    index,
                    attach_slot,
                    estimated_s: f64::NAN,
                });
                fresh.push((index, v.origin, v.destination));
            }
            self.seen = all.len();
            self.tracked.retain(|t| {
                let v = &all[t.index.index()];
                // Seen for the first time just now: its estimate comes below, its end next time.
                if v.active || t.estimated_s.is_nan() {
                    return true;
                }
                if v.reported == Position::At(v.destination) && t.estimated_s.is_finite() {
                    let arrival = (v.since - 1).max(t.attach_slot as i64) as u64;
                    ended.push((t.estimated_s, (arrival - t.attach_slot) as f64 * slot_s));
                }
                false
            });
            if !fresh.is_empty() {
                c.bs.estimate_all(net, &mut self.estimates);
            }
            self.last_slot = slot;
        }
        if !fresh.is_empty() {
            self.costs.clear();
            self.costs
                .extend(self.estimates.iter().map(|e| e.travel_time_s.max(0.0)));
            let mut by_dest: HashMap<IntersectionId, Vec<(VehicleId, IntersectionId)>> =
                HashMap::new();
            for (v, o, d) in fresh {
                by_dest.entry(d).or_default().push((v, o));
            }
            let mut est: HashMap<VehicleId, f64> = HashMap::new();
            for (d, vs) in by_dest {
                let costs = self.sp.costs_to(net, d, &self.costs);
                for (v, o) in vs {
                    est.insert(v, costs[o.index()]);
                }
            }
            for t in self.tracked.iter_mut().rev() {
                if !t.estimated_s.is_nan() {
                    break;
                }
                t.estimated_s = est.get(&t.index).copied().unwrap_or(f64::INFINITY);
            }
        }
        if !ended.is_empty() {
            let mut g = match hub.trips.lock() {
                Ok(g) => g,
                Err(p) => p.into_inner(),
            };
            for (e, r) in ended {
                g.record(e, r);
            }
        }
        Ok(true)
    }

    /// The next frame (one short lock for the dots, plus the summary's).
    fn frame(&mut self, cell: &CellHandle, hub: &Hub) -> Result<Frame, super::CellError> {
        let net = cell.network();
        let mut inter = vec![0u32; net.num_intersections()];
        let (slot, dots) = {
            let c = cell.cell()?;
            c.bs.estimate_all(net, &mut self.estimates);
            let n = self.tracked.len();
            let stride = n.div_ceil(MAX_DOTS).max(1);
            let mut dots = Vec::with_capacity(n.min(MAX_DOTS));
            for (k, t) in self.tracked.iter().enumerate() {
                let v = &c.bs.vehicles()[t.index.index()];
                if !v.active {
                    continue;
                }
                if let Position::At(m) = v.reported {
                    inter[m.index()] += 1;
                }
                if k % stride == 0 {
                    let (x, y) = xy(net, v.reported);
                    let round = |z: f64| (z * 10.0).round() / 10.0;
                    dots.push([round(x), round(y), c.bs.aoi(t.index) as f64]);
                }
            }
            (c.bs.slot(), dots)
        };
        let summary = cell.summary_view(&hub.trips())?;
        let ms = |x: f64| {
            if x.is_finite() {
                (x * 1000.0).round() / 1000.0
            } else {
                0.0
            }
        };
        let links = LinkSeries {
            flow: self.estimates.iter().map(|e| e.flow).collect(),
            congestion: self
                .estimates
                .iter()
                .map(|e| {
                    if e.capacity > 0.0 {
                        ms(e.flow / e.capacity)
                    } else {
                        0.0
                    }
                })
                .collect(),
            travel_time_s: self.estimates.iter().map(|e| ms(e.travel_time_s)).collect(),
            aoi_sum_slots: self.estimates.iter().map(|e| e.aoi_sum_slots).collect(),
        };
        self.seq += 1;
        Ok(Frame {
            seq: self.seq,
            slot,
            server_time_ms: now_ms(),
            vehicles: Dots {
                total: summary.vehicles,
                sampled: dots.len() < summary.vehicles,
                dots,
            },
            summary,
            links,
            intersection_vehicles: inter,
        })
    }
}

/// Why an event stream could not be opened.
pub enum Refused {
    /// The producer is not running (no runtime, or the server is shutting down).
    Unavailable,
    /// [`MAX_CLIENTS`] streams are open.
    TooMany,
}

/// Releases a client slot when its stream ends.
struct Slot(Arc<AtomicUsize>);
impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// A new event stream: the latest frame at once, then every frame as published.
pub fn stream(
    hub: &Hub,
) -> Result<Sse<impl tokio_stream::Stream<Item = Result<Event, Infallible>>>, Refused> {
    let mut rx = hub.subscribe().ok_or(Refused::Unavailable)?;
    let taken = hub.clients.fetch_add(1, Ordering::AcqRel);
    let slot = Slot(hub.clients.clone());
    if taken >= MAX_CLIENTS {
        return Err(Refused::TooMany);
    }
    let (out, out_rx) = mpsc::channel::<Result<Event, Infallible>>(2);
    let first = hub.latest();
    let skipped = hub.skipped.clone();
    tokio::spawn(async move {
        let _slot = slot;
        let event = |data: &str| {
            Ok(Event::default()
                .event("frame")
                .retry(Duration::from_secs(2))
                .data(data))
        };
        if let Some(f) = first {
            if out.send(event(&f)).await.is_err() {
                return;
            }
        }
        loop {
            match rx.recv().await {
                Ok(f) => {
                    if out.send(event(&f)).await.is_err() {
                        return; // the client went away
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    skipped.fetch_add(n, Ordering::Relaxed);
                    tracing::debug!(skipped = n, "slow event client skipped ahead");
                }
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    });
    Ok(Sse::new(ReceiverStream::new(out_rx)).keep_alive(KeepAlive::default()))
}
