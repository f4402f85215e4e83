//! One slot of the cell: advance the BS, grant RBs, record and push the grants.
//!
//! Per slot ([`CellHandle::tick`]): the BS moves to the next slot (after the first), takes
//! the slot's link estimates, the scheduler grants RBs (checked against C1/C2), the grants
//! are recorded so reports can be checked against them, and pushed to the vehicles' streams
//! after the lock is released. The cell then tells `SlotEnded`.

use super::events::{CellEvent, Room, SlotEnded};
use super::state::SlotGrant;
use super::CellHandle;
use crate::policy::Observation;
use crate::server::config::CellError;
use tokio::sync::mpsc;

impl CellHandle {
    /// Runs one slot; returns its number.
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
        let grant_error = match c
            .checker
            .check(&c.grants, inner.rbs, bs.vehicles().len(), |v| {
                bs.vehicle(v).active
            }) {
            Ok(()) => false,
            Err(e) => {
                tracing::error!(slot, error = %e, "scheduler broke C1/C2; no grants this slot");
                c.grants.clear();
                true
            }
        };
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
        let granted = c.grants.len() as u32;
        drop(guard);
        let mut closed = Vec::new();
        let mut dropped = 0u32;
        for (v, tx, msg) in outbox {
            match tx.try_send(msg) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => dropped += 1,
                Err(mpsc::error::TrySendError::Closed(_)) => closed.push(v),
            }
        }
        let mut c = self.cell()?;
        for v in closed {
            // Only if it is still that closed stream (not one opened since).
            if c.streams[v.index()].as_ref().is_some_and(|s| s.is_closed()) {
                c.streams[v.index()] = None;
            }
        }
        let ended = SlotEnded {
            slot,
            grants: granted,
            dropped,
            grant_error,
        };
        self.emit(&mut Room::default(), CellEvent::SlotEnded(ended));
        Ok(slot)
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
    pub fn touch(&self, id: &str) -> Result<crate::model::VehicleId, CellError> {
        let mut e = self
            .0
            .vehicles
            .get_mut(id)
            .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        e.last_heard = std::time::Instant::now();
        Ok(e.index)
    }
}
