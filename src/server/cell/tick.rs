//! One slot of the cell: advance the BS, grant RBs, record and push the grants.
//!
//! Per slot ([`CellHandle::tick`]): the BS moves to the next slot (after the first), takes
//! the slot's link estimates, the scheduler grants RBs (checked against C1/C2), the grants
//! are recorded so reports can be checked against them, and pushed to the vehicles' streams
//! after the lock is released. The cell then tells `SlotEnded`.
//!
//! Grants go first to vehicles that use them: an RB the scheduler gave to a vehicle that left
//! its last `u` grants unused, within `2^min(u, 6)` slots of its last grant, is handed to the
//! responsive vehicle with the largest AoI that has none this slot ([`prefer_responsive`]), so
//! attached-but-silent clients (a Sybil flood) cannot take the real fleet's RBs. A vehicle that
//! has never reported, has left `unused_grants_to_evict` (when > 0; off by default) grants
//! unused while its grant stream was open (it was told of them) and still has not reported a
//! silence timeout after the first of them, is detached ([`CellHandle::sweep_unresponsive`]) —
//! even if it keeps calling. Opening its first stream clears what it could not have heard of.

use super::events::{CellEvent, Room, SlotEnded};
use super::state::{Cell, SlotGrant};
use super::CellHandle;
use crate::model::VehicleId;
use crate::policy::Observation;
use crate::server::config::CellError;
use crate::server::identity::Caller;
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
        let now_ms = crate::api::now_ms();
        c.watch.update(&inner.network, &c.estimates, slot, now_ms);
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
        prefer_responsive(c, slot);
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
            let expired = c.recent.pop_front().map(|(_, r)| r).unwrap_or_default();
            let evict_after = inner.cfg.limits.unused_grants_to_evict;
            let patience = inner.cfg.silence_timeout;
            let now = std::time::Instant::now();
            for &(holder, used) in &expired {
                if let (Some(v), false) = (holder, used) {
                    let i = v.index();
                    c.unused[i] = c.unused[i].saturating_add(1);
                    // Eviction counts only the grants it was told of (its stream was open).
                    if c.streams[i].is_some() {
                        c.ignored[i] = c.ignored[i].saturating_add(1);
                        let first = *c.first_ignored[i].get_or_insert(now);
                        let long = now.saturating_duration_since(first) >= patience;
                        if evict_after > 0 && !c.reported[i] && c.ignored[i] >= evict_after && long
                        {
                            c.unresponsive.push(v);
                        }
                    }
                }
            }
            expired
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
            c.granted_at[g.vehicle.index()].mark(slot);
            if let Some(tx) = &c.streams[g.vehicle.index()] {
                let msg = SlotGrant {
                    slot,
                    rb: g.rb.0,
                    aoi_slots: c.bs.aoi(g.vehicle),
                    redirect: None,
                };
                outbox.push((g.vehicle, tx.clone(), msg));
            }
        }
        c.recent.push_back((slot, row));
        let granted = c.grants.len() as u32;
        let estimates = c.estimates.clone();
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
        let changes = c.watch.take_events();
        self.tell_watch(changes);
        let ended = SlotEnded {
            slot,
            grants: granted,
            dropped,
            grant_error,
            estimates,
            slowed_roads: c.watch.slowed_ids(),
        };
        self.emit(&mut Room::default(), CellEvent::SlotEnded(ended));
        Ok(slot)
    }

    /// Opens `id`'s grant stream for `caller` (replacing an earlier one, which ends).
    pub fn subscribe(
        &self,
        id: &str,
        caller: &Caller,
    ) -> Result<mpsc::Receiver<SlotGrant>, CellError> {
        self.credentialed("Grants", caller)?;
        let mut e = self
            .0
            .vehicles
            .get_mut(id)
            .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        self.authorize("Grants", &e, caller)?;
        e.last_heard = std::time::Instant::now();
        let mut c = self.cell()?;
        if c.closed {
            return Err(CellError::Unavailable);
        }
        if !c.bs.vehicle(e.index).active {
            return Err(CellError::NotFound(id.to_owned()));
        }
        let (tx, rx) = mpsc::channel(self.0.cfg.grant_buffer);
        let i = e.index.index();
        // Its first stream is a fresh start: the grants it could not hear of do not hold it
        // back. (Once it has ignored one, re-opening the stream resets nothing.)
        if !c.reported[i] && c.ignored[i] == 0 {
            c.unused[i] = 0;
        }
        c.streams[i] = Some(tx);
        Ok(rx)
    }
}

/// Whether a vehicle that left its last `unused` grants unused, last granted in `last`, may
/// hold a grant in `slot`: always, if it used its last one; else once `2^min(unused, 6)` slots
/// have passed since its last grant (measured from its own last grant, so that no scheduler's
/// rhythm can keep a demoted vehicle from ever being served).
fn eligible(unused: u32, last: Option<u64>, slot: u64) -> bool {
    if unused == 0 {
        return true;
    }
    let wait = 1u64 << unused.min(6);
    last.is_none_or(|l| slot.saturating_sub(l) >= wait)
}

/// Hands the RBs the scheduler gave to vehicles not [`eligible`] this slot to the eligible
/// active vehicles without a grant, largest AoI first; an RB nobody eligible can take stays
/// where it was (an idle RB helps nobody).
fn prefer_responsive(c: &mut Cell, slot: u64) {
    let unused = &c.unused;
    let history = &c.granted_at;
    let ok = |v: usize| eligible(unused[v], history[v].last(), slot);
    let demoted: Vec<usize> = (0..c.grants.len())
        .filter(|&i| !ok(c.grants[i].vehicle.index()))
        .collect();
    if demoted.is_empty() {
        return;
    }
    let mut granted = vec![false; c.bs.vehicles().len()];
    for g in &c.grants {
        granted[g.vehicle.index()] = true;
    }
    let mut takers: Vec<(u64, usize)> =
        c.bs.vehicles()
            .iter()
            .enumerate()
            .filter(|&(v, bv)| bv.active && !granted[v] && ok(v))
            .map(|(v, _)| (c.bs.aoi(VehicleId::from_index(v)), v))
            .collect();
    takers.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    for (i, &(_, v)) in demoted.iter().zip(&takers) {
        c.grants[*i].vehicle = VehicleId::from_index(v);
    }
}
