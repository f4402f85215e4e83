//! Attach: a vehicle enters the cell and its trip begins.
//!
//! The vehicle id, origin and destination are validated first (a refusal changes nothing);
//! then, under the vehicle's map entry and the cell mutex, the BS registers it — in the record
//! of a departed vehicle once that record's grants can no longer be reported on, so a
//! long-running cell's tables stay the fleet's size — and the cell tells `TripStarted`.
//! An attach is refused before it changes anything when the caller's certificate (mutual
//! TLS) does not name the id, or when the cell, the peer's share or the peer's attach rate is
//! exhausted ([`super::admission`]). The answer carries the session's token, which every later
//! call of the vehicle must present ([`crate::server::identity`]).

use super::admission::Refusal;
use super::events::{CellEvent, Denial, Room, TripStarted};
use super::state::{Cell, VehicleEntry};
use super::CellHandle;
use crate::model::{IntersectionId, Position, VehicleId};
use crate::server::config::CellError;
use crate::server::identity::{Caller, SessionToken, TokenDigest};
use dashmap::mapref::entry::Entry;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, MutexGuard};
use std::time::Instant;

/// The answer to an attach.
#[derive(Clone, Debug, PartialEq)]
pub struct Attached {
    pub session_id: String,
    /// The session's credential (only its digest is kept).
    pub token: SessionToken,
    pub vehicle_index: u32,
    pub current_slot: u64,
}

impl CellHandle {
    /// Attaches `id` standing at `origin`, bound for `destination`. With a database, room to
    /// record the trip is taken first (a full queue refuses the attach, changing nothing);
    /// under `--durability commit` the answer waits for the trip's row to commit, and an
    /// attach whose row does not commit in time is taken back and refused.
    pub async fn attach(
        &self,
        id: &str,
        origin: &str,
        destination: &str,
        caller: &Caller,
    ) -> Result<Attached, CellError> {
        let mut room = self.room_for("Attach")?;
        self.commit_ack(&mut room);
        let attached = self.attach_in(&mut room, id, origin, destination, caller)?;
        if let Err(e) = self.committed(&mut room).await {
            self.take_back(id, &attached.session_id).await;
            return Err(e);
        }
        // In a city, its session record outlives this cell (`rehome`).
        self.publish_owned(id, &attached.session_id);
        Ok(attached)
    }

    /// Ends the trip of session `session` as `interrupted` if `id` is still in it: an attach
    /// whose row did not commit in time, so that a retry finds the vehicle free. The end is
    /// recorded with room waited for (a bounded wait: the commit timeout), so the row, if it
    /// commits late, is closed.
    async fn take_back(&self, id: &str, session: &str) {
        let within = self.0.cfg.durability.commit_timeout;
        let mut room = tokio::time::timeout(within, self.reserve())
            .await
            .unwrap_or_default();
        let removed = self.0.vehicles.remove_if(id, |_, e| &*e.session == session);
        if let Some((_, e)) = removed {
            let _ = self.leave(&mut room, &e, crate::store::TripOutcome::Interrupted);
            tracing::warn!(vehicle = %id, "attach taken back: its trip's row did not commit in time");
        }
    }

    /// [`CellHandle::attach`] with the room already reserved: synchronous, so no
    /// lock it takes can be held across an `.await`.
    fn attach_in(
        &self,
        room: &mut Room,
        id: &str,
        origin: &str,
        destination: &str,
        caller: &Caller,
    ) -> Result<Attached, CellError> {
        use crate::api::convert::{intersection, vehicle_id, FieldError};
        let net = &self.0.network;
        let id = vehicle_id("vehicle_id", id)?;
        let origin = intersection(net, "origin", origin)?;
        let destination = intersection(net, "destination", destination)?;
        if origin == destination {
            return Err(FieldError::new("destination", "must differ from origin").into());
        }
        if !caller.may_speak_for(id) {
            return Err(self.deny(
                "Attach",
                Denial::Certificate,
                format!("the client certificate does not name vehicle {id:?}"),
            ));
        }
        let token = SessionToken::generate()
            .map_err(|e| CellError::Internal(format!("no randomness for a session token: {e}")))?;
        let n = self.0.sessions.fetch_add(1, Relaxed);
        let session: Arc<str> = format!("{:x}-{n}", self.0.epoch).into();
        // A session this vehicle left suspended by a restart ends first: it attached anew.
        self.end_suspended(id)?;
        let at_ms = crate::api::now_ms();
        let (index, now, vehicle, c) = self.enter(Entering {
            method: "Attach",
            id,
            origin,
            destination,
            session: session.clone(),
            token: token.digest(),
            at: crate::model::Position::At(origin),
            credit_slots: 0,
            hops: 0,
            aoi_slots: None,
            attached_at_ms: at_ms,
            caller,
        })?;
        let started = TripStarted {
            session: session.clone(),
            vehicle,
            index,
            origin,
            destination,
            slot: now,
            token: token.digest(),
            at_ms,
        };
        self.emit(room, CellEvent::TripStarted(started));
        drop(c);
        tracing::debug!(vehicle = %id, index = index.0, "attached");
        Ok(Attached {
            session_id: session.to_string(),
            token,
            vehicle_index: index.0,
            current_slot: now,
        })
    }
}

/// What [`CellHandle::enter`] registers: a new attachment, or a resumed one.
pub(super) struct Entering<'a> {
    pub method: &'static str,
    pub id: &'a str,
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    pub session: Arc<str>,
    pub token: TokenDigest,
    /// Where it stands (an attach: its origin).
    pub at: Position,
    /// Slots of the trip already driven before this attachment (a resumed trip).
    pub credit_slots: u64,
    /// Next hops already answered on the trip.
    pub hops: u32,
    /// Its AoI when it is handed over from another cell (kept, not reset: the position it
    /// gives with its `Resume` is no report on a granted RB); None: as fresh as a report.
    pub aoi_slots: Option<u64>,
    /// When the trip began (ms since the Unix epoch).
    pub attached_at_ms: i64,
    pub caller: &'a Caller,
}

impl CellHandle {
    /// Admits and registers a vehicle in the model and the map: the part attach and resume
    /// share. Returns its index, the slot, its id and the cell still locked (the caller tells
    /// the event under it). Refused (nothing changed) when the id is taken or a limit is hit.
    pub(super) fn enter(
        &self,
        e: Entering<'_>,
    ) -> Result<(VehicleId, u64, Arc<str>, MutexGuard<'_, Cell>), CellError> {
        let net = &self.0.network;
        let Entry::Vacant(slot) = self.0.vehicles.entry(e.id.to_owned()) else {
            return Err(CellError::AlreadyExists(e.id.to_owned()));
        };
        let limits = &self.0.cfg.limits;
        let (max_vehicles, max_per_peer) = limits.caps(self.0.cfg.scenario.fleet.vehicles);
        let lim = super::admission::Limits {
            max_vehicles,
            max_per_peer,
            attach_rate_per_s: limits.attach_rate_per_peer,
        };
        let peer = e.caller.peer;
        // (Not `vehicles.len()`: that would wait for the shard this entry holds.)
        if let Err(why) = self.0.admission.admit(&lim, peer, Instant::now()) {
            let words = match why {
                Refusal::CellFull => format!(
                    "the cell is full: {} vehicles attached (--max-vehicles)",
                    lim.max_vehicles
                ),
                Refusal::PeerFull => format!(
                    "this address has {} vehicles attached (--max-vehicles-per-peer)",
                    lim.max_per_peer
                ),
                Refusal::PeerRate => format!(
                    "too many attaches from this address (--attach-rate-per-peer {} per s)",
                    lim.attach_rate_per_s
                ),
            };
            return Err(self.deny(e.method, Denial::Admission(why), words));
        }
        let mut c = match self.cell() {
            Ok(c) if !c.closed => c,
            other => {
                self.0.admission.release(peer);
                return Err(other.err().unwrap_or(CellError::Unavailable));
            }
        };
        let (origin, destination) = (e.origin, e.destination);
        let a0 = e
            .aoi_slots
            .unwrap_or(self.0.cfg.scenario.fleet.initial_aoi_slots);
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
                c.unused.push(0);
                c.reported.push(false);
                c.ignored.push(0);
                c.first_ignored.push(None);
                c.granted_at.push(Default::default());
                c.bs.attach(origin, destination, a0)
            }
        };
        c.unused[index.index()] = 0;
        c.reported[index.index()] = false;
        c.ignored[index.index()] = 0;
        c.first_ignored[index.index()] = None;
        c.granted_at[index.index()] = Default::default();
        if e.at != Position::At(origin) {
            match e.aoi_slots {
                // A handed-over vehicle stands where it says, its information as old as it was.
                Some(a) => c.bs.place_aged(index, e.at, a),
                // A resumed vehicle stands where it says: as fresh as a report.
                None => c.bs.report(index, e.at),
            }
        }
        let (start, came) = match e.at {
            Position::At(m) => (m, None),
            Position::On { link, .. } => (net.link(link).to, Some(link)),
        };
        // A resumed trip's estimate is the time already driven plus the cost to go from here,
        // comparable with its realised travel time, which counts the same credit.
        let estimated_s = c.cost_to_go(net, start, came, destination)
            + e.credit_slots as f64 * self.0.cfg.slot_ms / 1000.0;
        let vehicle: Arc<str> = e.id.into();
        slot.insert(VehicleEntry {
            id: vehicle.clone(),
            index,
            destination,
            session: e.session,
            attached_slot: now,
            credit_slots: e.credit_slots,
            estimated_s,
            hops: e.hops,
            last_seq: None,
            last_heard: Instant::now(),
            token: e.token,
            peer,
            fix: (e.at, now),
            speed_mps: 0.0,
            attached_at_ms: e.attached_at_ms,
            handing: None,
        });
        Ok((index, now, vehicle, c))
    }
}
