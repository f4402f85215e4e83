//! Live updates for the dashboard: a producer task, a bounded broadcast, and `GET
//! /api/v1/events` (server-sent events).
//!
//! The producer ([`spawn`]) is a live subscriber of the cell's event stream (its slot ends):
//! at the end of a slot, at most every [`FRAME_PERIOD`] and only while anyone listens, it builds one [`Frame`]
//! — the summary (with the cell's own trip statistics), the slot's per-link F̂, F̂/Ĉ, T̂ and
//! AoI, per-intersection vehicle counts, at most [`MAX_DOTS`] vehicle dots (an even sample
//! when there are more) and the roads the BS believes slowed — serialises it once and publishes it on a `tokio::sync::broadcast`
//! of [`CHANNEL_FRAMES`] frames. Publishing never waits: a client that falls behind loses the
//! oldest frames (`Lagged`) and continues with the newest, so a slow client never stalls the
//! server or other clients.
//!
//! A client may hold `TransportLimits::max_event_streams_per_ip` streams and all clients
//! together `max_event_streams` (docs/OVERLOAD.md); one more is refused (429 and 503) and
//! counted in `agdrp_http_shed_total{reason="events_per_ip"|"events_total"}`.
//!
//! The producer holds the cell weakly and ends when the cell closes (shutdown ends its event
//! stream) or is dropped; its sender goes with it, so every event stream ends and the HTTP
//! server can drain.

use super::views::Summary;
use crate::api::now_ms;
use crate::model::snap::xy;
use crate::server::cell::events::SlotEnded;
use crate::server::cell::{CellHandle, WeakCell};
use axum::response::sse::{Event, KeepAlive, Sse};
use dashmap::DashMap;
use prometheus::IntCounter;
use serde::Serialize;
use std::convert::Infallible;
use std::net::IpAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use utoipa::ToSchema;

/// How often a frame is published at most while anyone listens.
pub const FRAME_PERIOD: Duration = Duration::from_millis(250);
/// Most vehicle dots in one frame; beyond it an even sample is sent.
pub const MAX_DOTS: usize = 2000;
/// Frames the broadcast holds for slow clients before they skip ahead.
pub const CHANNEL_FRAMES: usize = 8;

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
    /// Roads the BS believes slowed (road index: links `2r`, `2r + 1`; `/api/v1/incidents`).
    pub slowed_roads: Vec<u32>,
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

/// A serialised frame and when it was made.
type Stamped = (Instant, Arc<str>);

/// What the HTTP handlers share with the producer.
#[derive(Clone)]
pub struct Hub {
    sender: Arc<RwLock<Option<broadcast::WeakSender<Arc<str>>>>>,
    latest: Arc<RwLock<Option<Stamped>>>,
    clients: Arc<Clients>,
    skipped: Arc<AtomicU64>,
}

/// The open streams, in all and by client address, and their caps.
struct Clients {
    total: AtomicUsize,
    by_ip: DashMap<IpAddr, usize>,
    max_total: usize,
    max_per_ip: usize,
    shed_total: IntCounter,
    shed_per_ip: IntCounter,
}

impl Hub {
    fn new(cell: &CellHandle) -> Self {
        let t = &cell.config().transport;
        let shed = &cell.metrics().http_shed;
        Hub {
            sender: Arc::new(RwLock::new(None)),
            latest: Arc::new(RwLock::new(None)),
            clients: Arc::new(Clients {
                total: AtomicUsize::new(0),
                by_ip: DashMap::new(),
                max_total: t.max_event_streams,
                max_per_ip: t.max_event_streams_per_ip,
                shed_total: shed.with_label_values(&["events_total"]),
                shed_per_ip: shed.with_label_values(&["events_per_ip"]),
            }),
            skipped: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The caps: streams in all, streams from one address.
    pub fn caps(&self) -> (usize, usize) {
        (self.clients.max_total, self.clients.max_per_ip)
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

/// Starts the producer for `cell` (on the current tokio runtime; without one, or once the
/// cell has closed, frames are unavailable) and returns its hub.
pub fn spawn(cell: &CellHandle) -> Hub {
    let hub = Hub::new(cell);
    let Ok(rt) = tokio::runtime::Handle::try_current() else {
        tracing::warn!("no tokio runtime: the dashboard's live events are off");
        return hub;
    };
    let Some(events) = cell.subscribe_slots() else {
        return hub;
    };
    let (tx, _) = broadcast::channel(CHANNEL_FRAMES);
    if let Ok(mut g) = hub.sender.write() {
        *g = Some(tx.downgrade());
    }
    rt.spawn(produce(cell.downgrade(), events, tx, hub.clone()));
    hub
}

async fn produce(
    weak: WeakCell,
    mut events: broadcast::Receiver<SlotEnded>,
    tx: broadcast::Sender<Arc<str>>,
    hub: Hub,
) {
    use broadcast::error::RecvError;
    let mut seq = 0u64;
    let mut last_frame: Option<Instant> = None;
    loop {
        let ended = match events.recv().await {
            Ok(ended) => ended,
            Err(RecvError::Lagged(_)) => continue,
            Err(RecvError::Closed) => break, // the cell closed: shutting down
        };
        let due = last_frame.is_none_or(|t| t.elapsed() >= FRAME_PERIOD);
        if !due || tx.receiver_count() == 0 {
            continue;
        }
        let Some(cell) = weak.upgrade() else { break };
        last_frame = Some(Instant::now());
        seq += 1;
        match frame(&cell, seq, &ended.slowed_roads) {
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
    if let Ok(mut g) = hub.latest.write() {
        *g = None;
    }
    tracing::debug!("dashboard event producer stopped");
}

/// Frame `seq`, from what the cell knows now.
fn frame(
    cell: &CellHandle,
    seq: u64,
    slowed_roads: &[u32],
) -> Result<Frame, crate::server::CellError> {
    let net = cell.network();
    let (slot, estimates) = cell.slot_estimates()?;
    let positions = cell.positions(MAX_DOTS)?;
    let round = |z: f64| (z * 10.0).round() / 10.0;
    let dots: Vec<[f64; 3]> = positions
        .sample
        .iter()
        .map(|&(p, aoi)| {
            let (x, y) = xy(net, p);
            [round(x), round(y), aoi as f64]
        })
        .collect();
    let summary = cell.summary_view()?;
    let ms = |x: f64| {
        if x.is_finite() {
            (x * 1000.0).round() / 1000.0
        } else {
            0.0
        }
    };
    let links = LinkSeries {
        flow: estimates.iter().map(|e| e.flow).collect(),
        congestion: estimates
            .iter()
            .map(|e| {
                if e.capacity > 0.0 {
                    ms(e.flow / e.capacity)
                } else {
                    0.0
                }
            })
            .collect(),
        travel_time_s: estimates.iter().map(|e| ms(e.travel_time_s)).collect(),
        aoi_sum_slots: estimates.iter().map(|e| e.aoi_sum_slots).collect(),
    };
    Ok(Frame {
        seq,
        slot,
        server_time_ms: now_ms(),
        vehicles: Dots {
            total: summary.vehicles,
            sampled: dots.len() < summary.vehicles,
            dots,
        },
        summary,
        links,
        intersection_vehicles: positions.at_intersection,
        slowed_roads: slowed_roads.to_vec(),
    })
}

/// Why an event stream could not be opened.
pub enum Refused {
    /// The producer is not running (no runtime, or the server is shutting down).
    Unavailable,
    /// `max_event_streams` streams are open (503).
    TooMany(usize),
    /// `max_event_streams_per_ip` streams are open from this address (429).
    TooManyFromIp(usize),
}

/// A client's place among the open streams, given back when its stream ends.
struct Slot {
    clients: Arc<Clients>,
    ip: Option<IpAddr>,
}

impl Slot {
    /// A place for a client at `ip` (None: unknown, only the total cap applies).
    fn take(clients: &Arc<Clients>, ip: Option<IpAddr>) -> Result<Slot, Refused> {
        let c = clients;
        let taken = c.total.fetch_add(1, Ordering::AcqRel);
        let mut slot = Slot {
            clients: c.clone(),
            ip: None,
        };
        if taken >= c.max_total {
            c.shed_total.inc();
            return Err(Refused::TooMany(c.max_total));
        }
        if let Some(ip) = ip {
            let mut n = c.by_ip.entry(ip).or_insert(0);
            if *n >= c.max_per_ip {
                drop(n);
                c.shed_per_ip.inc();
                c.by_ip.remove_if(&ip, |_, n| *n == 0);
                return Err(Refused::TooManyFromIp(c.max_per_ip));
            }
            *n += 1;
            slot.ip = Some(ip);
        }
        Ok(slot)
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let c = &self.clients;
        c.total.fetch_sub(1, Ordering::AcqRel);
        if let Some(ip) = self.ip {
            if let dashmap::Entry::Occupied(mut e) = c.by_ip.entry(ip) {
                *e.get_mut() -= 1;
                if *e.get() == 0 {
                    e.remove();
                }
            }
        }
    }
}

/// A client's place among the live streams, held for as long as its stream runs: event
/// streams and FCD recordings (`super::fcd`) share the caps.
pub struct StreamPlace(#[allow(dead_code)] Slot);

impl Hub {
    /// Takes a place for a live stream of a client at `ip`, or refuses it (counted).
    pub fn take_place(&self, ip: Option<IpAddr>) -> Result<StreamPlace, Refused> {
        Slot::take(&self.clients, ip).map(StreamPlace)
    }
}

/// A new event stream for a client at `peer`: the latest frame at once, then every frame as
/// published.
pub fn stream(
    hub: &Hub,
    peer: Option<IpAddr>,
) -> Result<Sse<impl tokio_stream::Stream<Item = Result<Event, Infallible>>>, Refused> {
    let mut rx = hub.subscribe().ok_or(Refused::Unavailable)?;
    let slot = Slot::take(&hub.clients, peer)?;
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
