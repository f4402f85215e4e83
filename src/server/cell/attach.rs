//! Attach: a vehicle enters the cell and its trip begins.
//!
//! The vehicle id, origin and destination are validated first (a refusal changes nothing);
//! then, under the vehicle's map entry and the cell mutex, the BS registers it — in the record
//! of a departed vehicle once that record's grants can no longer be reported on, so a
//! long-running cell's tables stay the fleet's size — and the cell tells `TripStarted`.

use super::events::{CellEvent, Room, TripStarted};
use super::state::VehicleEntry;
use super::CellHandle;
use crate::server::config::CellError;
use dashmap::mapref::entry::Entry;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::Arc;
use std::time::Instant;

/// The answer to an attach.
#[derive(Clone, Debug, PartialEq)]
pub struct Attached {
    pub session_id: String,
    pub vehicle_index: u32,
    pub current_slot: u64,
}

impl CellHandle {
    /// Attaches `id` standing at `origin`, bound for `destination` (waits for room to record
    /// the trip first, when the server has a database).
    pub async fn attach(
        &self,
        id: &str,
        origin: &str,
        destination: &str,
    ) -> Result<Attached, CellError> {
        let mut room = self.reserve().await;
        self.attach_in(&mut room, id, origin, destination)
    }

    /// [`CellHandle::attach`] with the room already reserved: synchronous, so no
    /// lock it takes can be held across an `.await`.
    fn attach_in(
        &self,
        room: &mut Room,
        id: &str,
        origin: &str,
        destination: &str,
    ) -> Result<Attached, CellError> {
        use crate::api::convert::{intersection, vehicle_id, FieldError};
        let net = &self.0.network;
        let id = vehicle_id("vehicle_id", id)?;
        let origin = intersection(net, "origin", origin)?;
        let destination = intersection(net, "destination", destination)?;
        if origin == destination {
            return Err(FieldError::new("destination", "must differ from origin").into());
        }
        let Entry::Vacant(slot) = self.0.vehicles.entry(id.to_owned()) else {
            return Err(CellError::AlreadyExists(id.to_owned()));
        };
        let mut c = self.cell()?;
        if c.closed {
            return Err(CellError::Unavailable);
        }
        let a0 = self.0.cfg.scenario.fleet.initial_aoi_slots;
        let now = c.bs.slot();
        // Reuse a departed vehicle's record once its grants can no longer be reported on
        // (older than the grace), so the tables stay the fleet's size.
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
        let estimated_s = c.cost_to_go(net, origin, destination);
        let n = self.0.sessions.fetch_add(1, Relaxed);
        let session: Arc<str> = format!("{:x}-{n}", self.0.epoch).into();
        let vehicle: Arc<str> = id.into();
        slot.insert(VehicleEntry {
            id: vehicle.clone(),
            index,
            destination,
            session: session.clone(),
            attached_slot: now,
            estimated_s,
            hops: 0,
            last_seq: None,
            last_heard: Instant::now(),
        });
        let started = TripStarted {
            session: session.clone(),
            vehicle,
            index,
            origin,
            destination,
            slot: now,
            at_ms: crate::api::now_ms(),
        };
        self.emit(room, CellEvent::TripStarted(started));
        drop(c);
        tracing::debug!(vehicle = %id, index = index.0, "attached");
        Ok(Attached {
            session_id: session.to_string(),
            vehicle_index: index.0,
            current_slot: now,
        })
    }
}
