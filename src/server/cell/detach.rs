//! Detach: a trip ends — the vehicle asked, arrived, fell silent, or the server shut down.
//!
//! Every way out goes through [`CellHandle::leave`], which removes the vehicle from the model
//! (its record is freed for reuse after a quarantine), closes its grant stream and tells
//! `TripEnded` with the trip's exact figures, under the cell mutex.

use super::events::{CellEvent, Room, TripEnded};
use super::state::VehicleEntry;
use super::CellHandle;
use crate::model::VehicleId;
use crate::server::config::CellError;
use crate::server::identity::Caller;
use crate::store::TripOutcome;
use std::time::Instant;

impl CellHandle {
    /// Detaches `id` on request. Room to record the trip's end is taken first (a full queue
    /// refuses the detach, changing nothing); under `--durability commit` the answer waits for
    /// the end's row to commit (UNAVAILABLE past the timeout: the vehicle is detached, and its
    /// end will be written, or closed as `interrupted` by the next start's reconciliation).
    pub async fn detach(&self, id: &str, caller: &Caller) -> Result<(), CellError> {
        self.credentialed("Detach", caller)?;
        let mut room = self.room_for("Detach")?;
        self.commit_ack(&mut room);
        self.detach_in(&mut room, id, caller)?;
        self.committed(&mut room).await
    }

    /// [`CellHandle::detach`] with the room already reserved: synchronous, so no
    /// lock it takes can be held across an `.await`.
    fn detach_in(&self, room: &mut Room, id: &str, caller: &Caller) -> Result<(), CellError> {
        // Checked under the entry, so the session cannot change between check and removal.
        let mut refused = None;
        let removed =
            self.0
                .vehicles
                .remove_if(id, |_, e| match self.authorize("Detach", e, caller) {
                    Ok(()) => true,
                    Err(err) => {
                        refused = Some(err);
                        false
                    }
                });
        if let Some(err) = refused {
            return Err(err);
        }
        let (_, e) = removed.ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        self.leave(room, &e, TripOutcome::Detached)?;
        tracing::debug!(vehicle = %id, "detached");
        Ok(())
    }

    /// Ends `id`'s trip as `outcome` if it is still the attachment with model index `index`;
    /// the trip's end if it was.
    pub(super) fn end_if(
        &self,
        room: &mut Room,
        id: &str,
        index: VehicleId,
        outcome: TripOutcome,
    ) -> Result<Option<TripEnded>, CellError> {
        match self.0.vehicles.remove_if(id, |_, e| e.index == index) {
            Some((_, e)) => Ok(Some(self.leave(room, &e, outcome)?)),
            None => Ok(None),
        }
    }

    /// Removes `e`'s vehicle from the model and tells how its trip ended; returns that.
    pub(super) fn leave(
        &self,
        room: &mut Room,
        e: &VehicleEntry,
        outcome: TripOutcome,
    ) -> Result<TripEnded, CellError> {
        let mut c = self.cell()?;
        self.unregister(&mut c, e);
        let slot = c.bs.slot();
        let slot_s = self.0.cfg.slot_ms / 1000.0;
        let ended = TripEnded {
            session: e.session.clone(),
            vehicle: e.id.clone(),
            outcome,
            attached_slot: e.attached_slot,
            slot,
            travel_time_s: (outcome == TripOutcome::Arrived)
                .then(|| (slot.saturating_sub(e.attached_slot) + e.credit_slots) as f64 * slot_s),
            estimated_s: e.estimated_s,
            hops: e.hops,
            at_ms: crate::api::now_ms(),
        };
        self.emit(room, CellEvent::TripEnded(ended.clone()));
        Ok(ended)
    }

    /// Takes `e`'s vehicle out of the model (its record freed for reuse after the quarantine)
    /// and closes its grant stream: the part every way out of the cell shares.
    pub(super) fn unregister(&self, c: &mut super::state::Cell, e: &VehicleEntry) {
        self.0.admission.release(e.peer);
        let index = e.index;
        if c.bs.vehicle(index).active {
            c.bs.detach(index);
            let now = c.bs.slot();
            c.free.push_back((index, now));
        }
        c.streams[index.index()] = None;
    }

    /// The vehicles silent for longer than the configured timeout at `now`.
    fn silent(&self, now: Instant) -> Vec<(String, VehicleId)> {
        let limit = self.0.cfg.silence_timeout;
        self.0
            .vehicles
            .iter()
            .filter(|e| now.saturating_duration_since(e.last_heard) > limit)
            .map(|e| (e.key().clone(), e.index))
            .collect()
    }

    /// Detaches every vehicle silent for longer than the configured timeout at `now` (each
    /// with room to record its trip's end: while the durable queue is full the rest wait for
    /// the next sweep); returns how many.
    pub async fn sweep_silent(&self, now: Instant) -> usize {
        let silent = self.silent(now);
        if silent.is_empty() {
            return 0;
        }
        let limit = self.0.cfg.silence_timeout;
        let mut ended = 0;
        for (id, index) in &silent {
            let Ok(mut room) = self.0.bus.try_reserve() else {
                break;
            };
            // Re-check under the entry: it may have been heard from since.
            let removed = self.0.vehicles.remove_if(id, |_, e| {
                e.index == *index && now.saturating_duration_since(e.last_heard) > limit
            });
            if let Some((_, e)) = removed {
                if self.leave(&mut room, &e, TripOutcome::Silent).is_ok() {
                    tracing::info!(vehicle = %id, "detached after silence");
                    ended += 1;
                }
            }
        }
        ended
    }

    /// Detaches the vehicles that never reported and left too many grants unused (told by the
    /// slot that expired their grants; each after room to record its trip's end, as
    /// `silent`); returns how many.
    pub async fn sweep_unresponsive(&self) -> usize {
        let pending = match self.cell() {
            Ok(mut c) if !c.unresponsive.is_empty() => std::mem::take(&mut c.unresponsive),
            _ => return 0,
        };
        let evict_after = self.0.cfg.limits.unused_grants_to_evict;
        let pending: std::collections::HashSet<_> = pending.into_iter().collect();
        // One pass over the map for all of them.
        let found: Vec<(String, crate::model::VehicleId)> = self
            .0
            .vehicles
            .iter()
            .filter(|e| pending.contains(&e.index))
            .map(|e| (e.key().clone(), e.index))
            .collect();
        let mut ended = 0;
        for (id, v) in found {
            let Ok(mut room) = self.0.bus.try_reserve() else {
                break;
            };
            // Still that attachment, still without a report?
            let still = |e: &VehicleEntry| {
                e.index == v
                    && self.cell().is_ok_and(|c| {
                        !c.reported[v.index()] && c.ignored[v.index()] >= evict_after
                    })
            };
            if let Some((_, e)) = self.0.vehicles.remove_if(&id, |_, e| still(e)) {
                if self.leave(&mut room, &e, TripOutcome::Silent).is_ok() {
                    tracing::info!(vehicle = %id, "detached: left its grants unused without ever reporting");
                    ended += 1;
                }
            }
        }
        ended
    }

    /// Ends every trip still open with `Shutdown` (after the listeners have drained), each
    /// after room to record its end, waited for until `deadline`; the trips left then stay
    /// open in the database, for the next start's reconciliation to close as `interrupted`.
    pub async fn end_open_trips(&self, deadline: tokio::time::Instant) -> usize {
        let open: Vec<String> = self.0.vehicles.iter().map(|e| e.key().clone()).collect();
        let mut ended = 0;
        for id in open {
            let Ok(mut room) = tokio::time::timeout_at(deadline, self.reserve()).await else {
                tracing::warn!(
                    left = self.0.vehicles.len(),
                    "no room to record the remaining trip ends before the deadline; the next start closes them as interrupted"
                );
                break;
            };
            if let Some((_, e)) = self.0.vehicles.remove(&id) {
                if self.leave(&mut room, &e, TripOutcome::Shutdown).is_ok() {
                    ended += 1;
                }
            }
        }
        ended
    }
}
