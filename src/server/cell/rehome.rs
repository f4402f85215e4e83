//! A cell that dies: its vehicles re-home to a neighbour with their sessions (docs/CLUSTER.md
//! "A cell that dies").
//!
//! Every cell of a city writes each vehicle it attaches into the sessions bucket, `owned`
//! here ([`CellHandle::publish_owned`], off the answer path: the attach is answered first), so
//! that the record outlives the cell. A vehicle whose cell stops answering calls `Resume`
//! — its session id, its session token, where it stands, no handover token — at a neighbour;
//! the neighbour ([`CellHandle::rehome`]) takes it when the record's serving cell is dead to
//! it (no heartbeat for the liveness TTL, and this cell has been up that long itself, so a
//! cell that just started does not mistake a live cell it has not heard yet for a dead one):
//! it checks the token against the record, takes the record by compare-and-swap (a second
//! neighbour's take fails) and registers the vehicle where it says it stands, crediting the
//! trip's time driven since its attach and the hops the record holds. The trip goes on: its
//! row names this cell, and the dead cell's segment is written by this one. A vehicle whose
//! cell is alive is refused (FAILED_PRECONDITION, naming the cell): a live cell keeps its
//! vehicles. The bound (docs/CLUSTER.md): served by none for at most the TTL plus one
//! heartbeat plus the vehicle's retry interval, from when it first finds its cell gone.

use super::attach::Entering;
use super::events::{CellEvent, Denial, Handover, Room};
use super::resume::Resumed;
use super::state::{SlotGrant, VehicleEntry};
use super::CellHandle;
use crate::model::Position;
use crate::server::cluster::sessions::{self, SessionError, SessionRecord, SessionState};
use crate::server::config::CellError;
use crate::server::identity::{Caller, TokenDigest};
use std::sync::Arc;
use tokio::sync::mpsc;

impl CellHandle {
    /// `e`'s session record, owned by this cell, and its grants stream.
    pub(super) fn record_of(
        &self,
        e: &VehicleEntry,
    ) -> Result<(SessionRecord, Option<mpsc::Sender<SlotGrant>>), CellError> {
        let me = self.cluster().map_or(0, |k| k.config().cell);
        let c = self.cell()?;
        let b = c.bs.vehicle(e.index);
        let net = self.network();
        let rec = SessionRecord {
            vehicle: e.id.to_string(),
            session: e.session.to_string(),
            origin: net.intersection(b.origin).name.clone(),
            destination: net.intersection(e.destination).name.clone(),
            attached_at_ms: e.attached_at_ms,
            driven_slots: c.bs.slot().saturating_sub(e.attached_slot) + e.credit_slots,
            hops: e.hops,
            aoi_slots: c.bs.aoi(e.index),
            token_sha256: e.token.to_hex(),
            handover_sha256: None,
            state: SessionState::Owned,
            owner: me,
            from: me,
            redirected_at_ms: 0,
        };
        Ok((rec, c.streams[e.index.index()].clone()))
    }

    /// Writes `id`'s session `session` into the sessions bucket, owned here (a task: the
    /// attach that calls it has been answered). A failure is logged: the vehicle is served
    /// here all the same, it only cannot re-home if this cell dies.
    pub(super) fn publish_owned(&self, id: &str, session: &str) {
        let Some(store) = self.cluster().and_then(|k| k.sessions()) else {
            return;
        };
        let rec = match self.0.vehicles.get(id).filter(|e| &*e.session == session) {
            Some(e) => self.record_of(&e).map(|(r, _)| r),
            None => return,
        };
        let Ok(rec) = rec else { return };
        tokio::spawn(async move {
            let revision = match sessions::load(&store, &rec.vehicle).await {
                // A handover of this session wrote it first: that record is the newer.
                Ok(Some((r, _))) if r.session == rec.session => return,
                Ok(found) => found.map(|(_, rev)| rev),
                Err(e) => {
                    tracing::warn!(error = %e, vehicle = %rec.vehicle, "session record not written");
                    return;
                }
            };
            if let Err(e) = sessions::swap(&store, &rec, revision).await {
                tracing::warn!(error = %e, vehicle = %rec.vehicle, "session record not written");
            }
        });
    }

    /// Takes over `id`'s session `session` from a cell that died, the vehicle standing at
    /// `at` (see the module docs). NOT_FOUND when no record of the session is kept.
    pub async fn rehome(
        &self,
        id: &str,
        session: &str,
        at: Position,
        caller: &Caller,
    ) -> Result<Resumed, CellError> {
        self.credentialed("Resume", caller)?;
        let cluster = self
            .cluster()
            .ok_or_else(|| CellError::NotFound(format!("no session {session:?} here")))?;
        let me = cluster.config().cell;
        let store = cluster.sessions().ok_or(CellError::Unavailable)?;
        let gone = || {
            CellError::NotFound(format!(
                "vehicle {id:?} has no session {session:?} in this city (unknown, or ended): attach anew"
            ))
        };
        if !caller.may_speak_for(id) {
            return Err(self.deny(
                "Resume",
                Denial::Certificate,
                format!("the client certificate does not name vehicle {id:?}"),
            ));
        }
        let (rec, revision) = match sessions::load(&store, id).await {
            Ok(Some(x)) if x.0.session == session => x,
            Ok(_) => return Err(gone()),
            Err(e) => {
                tracing::warn!(error = %e, "sessions bucket unreadable");
                return Err(CellError::Unavailable);
            }
        };
        let token = caller.token.unwrap_or_else(|| TokenDigest::of(""));
        if !rec.token_matches(&token) {
            return Err(self.deny(
                "Resume",
                Denial::WrongToken,
                format!("the session token is not that of vehicle {id:?}'s session"),
            ));
        }
        // Who serves it: its owner, or while a handover is open the cell handing it.
        let serving = match rec.state {
            SessionState::Owned => rec.owner,
            SessionState::Handing => rec.from,
        };
        if serving == me || !cluster.is_dead(serving) {
            return Err(CellError::FailedPrecondition(format!(
                "vehicle {id:?}'s session is served by cell {serving}, which is alive: its calls go there"
            )));
        }
        let net = self.network();
        let (Some(origin), Some(destination)) = (
            net.intersection_by_name(&rec.origin),
            net.intersection_by_name(&rec.destination),
        ) else {
            return Err(CellError::FailedPrecondition(format!(
                "the session record of vehicle {id:?} names intersections this network lacks"
            )));
        };
        let mut room = self.room_for("Resume")?;
        let owned = SessionRecord {
            state: SessionState::Owned,
            owner: me,
            from: serving,
            handover_sha256: None,
            ..rec.clone()
        };
        let taken = match sessions::swap(&store, &owned, Some(revision)).await {
            Ok(rev) => rev,
            Err(SessionError::Conflict { .. }) => {
                return Err(CellError::FailedPrecondition(format!(
                    "vehicle {id:?}'s session was just taken by another cell: ask again"
                )))
            }
            Err(e) => {
                tracing::warn!(error = %e, "sessions bucket: the session could not be taken");
                return Err(CellError::Unavailable);
            }
        };
        let admitted =
            self.admit_rehomed(&mut room, (origin, destination), &rec, serving, at, caller);
        if admitted.is_err() {
            drop(room);
            // Not admitted (a limit, shutdown): the record back as it was, for another cell.
            let _ = sessions::swap(&store, &rec, Some(taken)).await;
        }
        admitted
    }

    /// Registers the re-homed vehicle (synchronous: the cell's lock never crosses an `.await`).
    fn admit_rehomed(
        &self,
        room: &mut Room,
        (origin, destination): (crate::model::IntersectionId, crate::model::IntersectionId),
        rec: &SessionRecord,
        dead: u32,
        at: Position,
        caller: &Caller,
    ) -> Result<Resumed, CellError> {
        let me = self.cluster().map_or(0, |k| k.config().cell);
        let token = caller.token.unwrap_or_else(|| TokenDigest::of(""));
        let now_ms = crate::api::now_ms();
        let driven_ms = (now_ms - rec.attached_at_ms).max(0) as f64;
        let credit_slots = (driven_ms * self.0.cfg.time_scale / self.0.cfg.slot_ms) as u64;
        let (index, slot, vehicle, c) = self.enter(Entering {
            method: "Resume",
            id: &rec.vehicle,
            origin,
            destination,
            session: rec.session.as_str().into(),
            token,
            at,
            credit_slots,
            hops: rec.hops,
            aoi_slots: None,
            attached_at_ms: rec.attached_at_ms,
            caller,
        })?;
        let handed = Handover {
            session: rec.session.as_str().into(),
            vehicle: Arc::clone(&vehicle),
            from: dead,
            to: me,
            origin,
            destination,
            attached_at_ms: rec.attached_at_ms,
            hops: rec.hops,
            token,
            latency_s: 0.0,
            at_ms: now_ms,
            rehomed: true,
        };
        self.emit(room, CellEvent::HandedIn(handed));
        drop(c);
        tracing::info!(vehicle = %vehicle, dead, "re-homed from a dead cell");
        Ok(Resumed {
            session_id: rec.session.clone(),
            vehicle_index: index.0,
            current_slot: slot,
            hops: rec.hops,
        })
    }
}
