//! Read-only queries on the cell, for the REST API, the dashboard's frames, `/metrics` and the
//! snapshots: what the cell knows, copied out under one short lock.
//!
//! None holds the mutex or a `DashMap` guard across an `.await` (they are all synchronous),
//! and the lock order is the cell's own: a vehicle entry is read and dropped before the cell
//! is locked. AoI is always the [`crate::model::BsView`]'s.

use super::CellHandle;
use crate::model::{IntersectionId, LinkEstimate, LinkId, Position, RoadId, VehicleId};
use crate::server::config::CellError;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The cell at a glance.
#[derive(Clone, Debug)]
pub struct Glance {
    pub slot: u64,
    /// Vehicles the BS holds as active.
    pub vehicles: usize,
    /// The BS's mean AoI of the active vehicles (slots).
    pub mean_aoi_slots: f64,
    /// RBs granted in the current slot.
    pub granted: usize,
    /// Vehicle records in the BS's tables (departed vehicles' records are reused, so this
    /// stays the largest fleet's size rather than growing with every trip).
    pub records: usize,
}

/// One attached vehicle as the BS sees it.
#[derive(Clone, Debug)]
pub struct VehicleRow {
    pub id: String,
    pub index: VehicleId,
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    pub reported: Position,
    pub aoi_slots: u64,
    pub next_hop: Option<IntersectionId>,
    pub last_seq: Option<u64>,
    /// The speed of its last accepted report (m/s; 0 until one).
    pub speed_mps: f64,
    /// Since it was last heard from.
    pub silent: Duration,
}

/// Where the attached vehicles were last reported.
#[derive(Clone, Debug, Default)]
pub struct Positions {
    /// Attached vehicles.
    pub total: usize,
    /// Every `stride`-th attached vehicle's position and AoI (at most `max` of them).
    pub sample: Vec<(Position, u64)>,
    /// Vehicles the BS places at each intersection.
    pub at_intersection: Vec<u32>,
}

/// What one vehicle entry holds, copied out of the map (no guard kept).
struct EntryCopy {
    id: String,
    index: VehicleId,
    last_seq: Option<u64>,
    speed_mps: f64,
    last_heard: Instant,
}

impl CellHandle {
    /// The slot, vehicles, mean AoI and grants, now.
    pub fn glance(&self) -> Result<Glance, CellError> {
        let c = self.cell()?;
        Ok(Glance {
            slot: c.bs.slot(),
            vehicles: c.bs.active_count(),
            mean_aoi_slots: c.bs.mean_aoi_slots().max(0.0),
            granted: c.grants.len(),
            records: c.bs.vehicles().len(),
        })
    }

    /// The link estimates of the current slot (what next hops answer with), and the slot.
    pub fn slot_estimates(&self) -> Result<(u64, Arc<Vec<LinkEstimate>>), CellError> {
        let c = self.cell()?;
        Ok((c.bs.slot(), c.estimates.clone()))
    }

    /// The BS's estimate of every link now, reports of this slot included; returns the slot.
    pub fn estimates_now(&self, out: &mut Vec<LinkEstimate>) -> Result<u64, CellError> {
        let c = self.cell()?;
        c.estimate_all(self.network(), out);
        Ok(c.bs.slot())
    }

    /// The BS's estimate of one link now.
    pub fn estimate_now(&self, l: LinkId) -> Result<LinkEstimate, CellError> {
        let c = self.cell()?;
        if c.remote.is_some() {
            let mut all = Vec::new();
            c.estimate_all(self.network(), &mut all);
            return all
                .get(l.index())
                .copied()
                .ok_or_else(|| CellError::Internal(format!("link {l} outside the network")));
        }
        Ok(c.bs.estimate(self.network(), l))
    }

    /// The BS's road AoI: Σ AoI of the vehicles it places on each road (both directions).
    pub fn road_aoi_slots(&self) -> Result<Vec<f64>, CellError> {
        let c = self.cell()?;
        let net = self.network();
        Ok((0..net.num_roads())
            .map(|r| {
                net.road_links(RoadId::from_index(r))
                    .iter()
                    .map(|&l| c.bs.link_aoi_slots(l))
                    .sum::<f64>()
            })
            .collect())
    }

    /// The RB scheduler's name.
    pub fn scheduler_name(&self) -> String {
        self.cell()
            .map(|c| c.scheduler.name().to_owned())
            .unwrap_or_default()
    }

    /// Up to `limit` attached vehicles with ids after `after`, in id order, whether more
    /// follow, and how many are attached. Ids are copied out of the map first (no guard
    /// kept), then the cell is locked once for the page.
    pub fn vehicles_after(
        &self,
        after: Option<&str>,
        limit: usize,
    ) -> Result<(Vec<VehicleRow>, bool, usize), CellError> {
        let mut ids: Vec<EntryCopy> = self
            .0
            .vehicles
            .iter()
            .filter(|e| after.is_none_or(|a| e.key().as_str() > a))
            .map(|e| EntryCopy {
                id: e.key().clone(),
                index: e.index,
                last_seq: e.last_seq,
                speed_mps: e.speed_mps,
                last_heard: e.last_heard,
            })
            .collect();
        let total = self.attached();
        ids.sort_unstable_by(|a, b| a.id.cmp(&b.id));
        let more = ids.len() > limit;
        ids.truncate(limit);
        Ok((self.rows(ids)?, more, total))
    }

    /// One attached vehicle, if it is attached.
    pub fn vehicle(&self, id: &str) -> Result<Option<VehicleRow>, CellError> {
        let entry = self.0.vehicles.get(id).map(|e| EntryCopy {
            id: e.key().clone(),
            index: e.index,
            last_seq: e.last_seq,
            speed_mps: e.speed_mps,
            last_heard: e.last_heard,
        });
        let Some(entry) = entry else {
            return Ok(None);
        };
        Ok(self.rows(vec![entry])?.pop())
    }

    fn rows(&self, entries: Vec<EntryCopy>) -> Result<Vec<VehicleRow>, CellError> {
        let now = Instant::now();
        let c = self.cell()?;
        Ok(entries
            .into_iter()
            .filter_map(|e| {
                let v = c.bs.vehicles().get(e.index.index())?;
                // Detached between the copy and the lock: no longer attached.
                if !v.active {
                    return None;
                }
                Some(VehicleRow {
                    index: e.index,
                    origin: v.origin,
                    destination: v.destination,
                    reported: v.reported,
                    aoi_slots: c.bs.aoi(e.index),
                    next_hop: v.next_hop,
                    last_seq: e.last_seq,
                    speed_mps: e.speed_mps,
                    silent: now.saturating_duration_since(e.last_heard),
                    id: e.id,
                })
            })
            .collect())
    }

    /// The attached vehicles' last reported positions: an even sample of at most `max`, and
    /// the count at each intersection.
    pub fn positions(&self, max: usize) -> Result<Positions, CellError> {
        let c = self.cell()?;
        let mut out = Positions {
            total: c.bs.active_count(),
            sample: Vec::with_capacity(c.bs.active_count().min(max)),
            at_intersection: vec![0; self.network().num_intersections()],
        };
        let stride = out.total.div_ceil(max.max(1)).max(1);
        let active = c.bs.vehicles().iter().enumerate().filter(|(_, v)| v.active);
        for (k, (i, v)) in active.enumerate() {
            if let Position::At(m) = v.reported {
                out.at_intersection[m.index()] += 1;
            }
            if k % stride == 0 && out.sample.len() < max {
                out.sample
                    .push((v.reported, c.bs.aoi(VehicleId::from_index(i))));
            }
        }
        Ok(out)
    }
}
