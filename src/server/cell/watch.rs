//! Incidents as the live cell sees them (issue #27 §5): the roads its estimates say have
//! slowed, and when.
//!
//! Every slot, on the estimates it schedules and routes on, the tick runs the model's
//! [`RoadWatch`] (T̂ of a link at 2× free flow slows its road; both links under 1.5× for 5 s
//! clear it) and the cell tells each change once, as [`CellEvent::RoadSlowed`] /
//! [`CellEvent::RoadCleared`] (the metrics count them). `GET /api/v1/incidents` and the
//! dashboard's frames read the same record: the roads slowed now, with since when, and the
//! last [`RECENT`] that cleared. The server knows no truth: a road shows here once the
//! vehicles on it have reported it slow (the probe estimator, `traffic.probe_half_life_s`,
//! sees that; BPR on stale flows mostly does not, docs/RESULTS.md).

use super::events::{CellEvent, Room};
use super::CellHandle;
use crate::model::watch::{road_factor, RoadChange, RoadWatch};
use crate::model::{LinkEstimate, Network, RoadId};
use crate::server::config::CellError;
use std::collections::VecDeque;
use std::sync::Arc;

/// Cleared incidents kept for the REST view and the dashboard.
pub const RECENT: usize = 32;

/// A road the cell believes slowed.
#[derive(Clone, Debug, PartialEq)]
pub struct SlowedRoad {
    pub road: RoadId,
    pub since_slot: u64,
    /// When it was first seen slowed (ms since the Unix epoch).
    pub since_ms: i64,
    /// T̂ / free flow of its slower link: when it slowed (events), or now (the view).
    pub factor: f64,
}

/// A slowed road that cleared.
#[derive(Clone, Debug, PartialEq)]
pub struct ClearedRoad {
    pub road: RoadId,
    pub since_slot: u64,
    pub since_ms: i64,
    pub slot: u64,
    pub at_ms: i64,
}

/// What `GET /api/v1/incidents` shows.
#[derive(Clone, Debug, PartialEq)]
pub struct IncidentsNow {
    pub slot: u64,
    /// By road id.
    pub slowed: Vec<SlowedRoad>,
    /// Newest first.
    pub recent: Vec<ClearedRoad>,
}

/// The cell's part: the watch and what it has seen.
#[derive(Debug, Default)]
pub(super) struct Watch {
    roads: RoadWatch,
    since_ms: Vec<i64>,
    changes: Vec<RoadChange>,
    recent: VecDeque<ClearedRoad>,
    /// Events of the last update, told by the tick.
    pending: Vec<CellEvent>,
    /// The roads slowed now, by id, rebuilt on a change.
    ids: Arc<Vec<u32>>,
}

impl Watch {
    /// The watch over `net` for slots of `slot_s` seconds.
    pub fn new(net: &Network, slot_s: f64) -> Self {
        let hold = (crate::model::watch::CLEAR_AFTER_S / slot_s).ceil() as u64;
        Watch {
            roads: RoadWatch::new(net, hold),
            since_ms: vec![0; net.num_roads()],
            ..Watch::default()
        }
    }

    /// Takes slot `slot`'s estimates; the changes wait in [`Watch::take_events`].
    pub fn update(&mut self, net: &Network, est: &[LinkEstimate], slot: u64, now_ms: i64) {
        self.changes.clear();
        self.roads.update(net, est, slot, &mut self.changes);
        if !self.changes.is_empty() {
            self.ids = Arc::new(self.roads.slowed().map(|(r, _)| r.0).collect());
        }
        for ch in &self.changes {
            match *ch {
                RoadChange::Slowed { road, slot, factor } => {
                    self.since_ms[road.index()] = now_ms;
                    self.pending.push(CellEvent::RoadSlowed(SlowedRoad {
                        road,
                        since_slot: slot,
                        since_ms: now_ms,
                        factor,
                    }));
                }
                RoadChange::Cleared { road, since, slot } => {
                    let cleared = ClearedRoad {
                        road,
                        since_slot: since,
                        since_ms: self.since_ms[road.index()],
                        slot,
                        at_ms: now_ms,
                    };
                    if self.recent.len() == RECENT {
                        self.recent.pop_back();
                    }
                    self.recent.push_front(cleared.clone());
                    self.pending.push(CellEvent::RoadCleared(cleared));
                }
            }
        }
    }

    /// The events of the last update, once.
    pub fn take_events(&mut self) -> Vec<CellEvent> {
        std::mem::take(&mut self.pending)
    }

    /// The record now, factors from `est`.
    pub fn now(&self, net: &Network, est: &[LinkEstimate], slot: u64) -> IncidentsNow {
        let ok = est.len() >= net.num_links();
        IncidentsNow {
            slot,
            slowed: self
                .roads
                .slowed()
                .map(|(road, since_slot)| SlowedRoad {
                    road,
                    since_slot,
                    since_ms: self.since_ms[road.index()],
                    factor: if ok { road_factor(net, est, road) } else { 0.0 },
                })
                .collect(),
            recent: self.recent.iter().cloned().collect(),
        }
    }

    /// The roads slowed now, by id (the dashboard's frames; shared, not copied).
    pub fn slowed_ids(&self) -> Arc<Vec<u32>> {
        self.ids.clone()
    }
}

impl CellHandle {
    /// The roads this cell believes slowed now, and the last that cleared.
    pub fn incidents(&self) -> Result<IncidentsNow, CellError> {
        let c = self.cell()?;
        Ok(c.watch.now(&self.0.network, &c.estimates, c.bs.slot()))
    }

    /// Tells the changes the last tick's watch saw (called by the tick, the cell held).
    pub(super) fn tell_watch(&self, events: Vec<CellEvent>) {
        for e in events {
            self.emit(&mut Room::default(), e);
        }
    }
}
