//! Restart without stranding vehicles: a trip the last run left open is *suspended* at the
//! start, and its vehicle may `Resume` it — same session, same token — from where it stands,
//! even mid-link, within `--resume-window-s`.
//!
//! The protocol (docs/API.md "Restarts"): a vehicle whose calls fail with UNAVAILABLE (the
//! server is restarting) reconnects and calls `Resume` with its vehicle id, its session id and
//! its current position, presenting its session token as it does on every call. The server
//! knows the session from the database (the trip row, open, with its token's SHA-256: the
//! token itself was never stored), checks the token against it in constant time, and
//! registers the vehicle as an attach would, at the position it reports (as fresh as a report).
//! The trip goes on: the same row, its hop count, and its travel time counting the model time
//! already driven. Refused (and nothing changes): a session the server does not hold, or one
//! past the window (NOT_FOUND: attach anew); a wrong token or another vehicle's session
//! (PERMISSION_DENIED); no token (UNAUTHENTICATED).
//!
//! A suspended session not resumed in time is ended as `interrupted` by the cell's sweep; an
//! `Attach` of its vehicle ends it at once. A graceful shutdown with a database leaves the
//! live trips open for the next run to suspend: a rolling restart strands nobody.

use super::attach::Entering;
use super::events::{CellEvent, Denial, TripEnded};
use super::state::Suspended;
use super::CellHandle;
use crate::model::Position;
use crate::server::config::CellError;
use crate::server::identity::{Caller, TokenDigest};
use crate::store::{OpenTrip, TripOutcome};
use std::sync::Arc;
use std::time::Instant;

/// The answer to a resume.
#[derive(Clone, Debug, PartialEq)]
pub struct Resumed {
    pub session_id: String,
    pub vehicle_index: u32,
    pub current_slot: u64,
    /// Next hops already answered on the trip.
    pub hops: u32,
}

impl CellHandle {
    /// Whether vehicles may resume their trips across a restart (a database and a window).
    pub fn resumes(&self) -> bool {
        self.is_persisted() && !self.0.cfg.durability.resume_window.is_zero()
    }

    /// Suspends the trips the last run left open, for their vehicles to resume within the
    /// window; returns how many (a row naming an intersection the network lacks or holding a
    /// malformed digest, or the older of a vehicle's two, is left to expire at once).
    pub fn suspend(&self, open: Vec<OpenTrip>) -> usize {
        let net = &self.0.network;
        let until = Instant::now() + self.0.cfg.durability.resume_window;
        let mut n = 0;
        for t in open {
            let parsed = (
                net.intersection_by_name(&t.origin),
                net.intersection_by_name(&t.destination),
                TokenDigest::from_hex(&t.token_sha256),
            );
            let (Some(origin), Some(destination), Some(token)) = parsed else {
                tracing::warn!(session = %t.session_id, "an open trip cannot be resumed (unknown intersection or bad digest); it ends at the first sweep");
                let s = Suspended {
                    session: t.session_id.as_str().into(),
                    origin: crate::model::IntersectionId::from_index(0),
                    destination: crate::model::IntersectionId::from_index(0),
                    token: TokenDigest::of(""),
                    attached_at_ms: t.attached_at_ms,
                    hops: t.hops,
                    until: Instant::now(),
                };
                self.expire(t.vehicle_id, s);
                continue;
            };
            let s = Suspended {
                session: t.session_id.as_str().into(),
                origin,
                destination,
                token,
                attached_at_ms: t.attached_at_ms,
                hops: t.hops,
                until,
            };
            if let Some(old) = self.0.suspended.insert(t.vehicle_id.clone(), s) {
                // Two open trips of one vehicle: only the newest can be resumed.
                self.expire(t.vehicle_id, old);
            }
            n += 1;
        }
        n
    }

    /// Keeps a suspended trip that can no longer be resumed for the next sweep to end.
    fn expire(&self, vehicle: String, s: Suspended) {
        if let Ok(mut e) = self.0.expired.lock() {
            e.push((vehicle, s));
        }
    }

    /// Trips suspended now.
    pub fn suspended(&self) -> usize {
        self.0.suspended.len()
    }

    /// Ends `id`'s suspended session as `interrupted` (it attached anew): refused with
    /// UNAVAILABLE, changing nothing, when its end has no room in the durable queue.
    pub(super) fn end_suspended(&self, id: &str) -> Result<(), CellError> {
        if !self.0.suspended.contains_key(id) {
            return Ok(());
        }
        let mut room = self.room_for("Attach")?;
        if let Some((vehicle, s)) = self.0.suspended.remove(id) {
            self.end_session(&mut room, &vehicle, &s);
        }
        Ok(())
    }

    fn end_session(&self, room: &mut super::Room, vehicle: &str, s: &Suspended) {
        let slot = self.slot().unwrap_or(0);
        let ended = TripEnded {
            session: s.session.clone(),
            vehicle: vehicle.into(),
            outcome: TripOutcome::Interrupted,
            attached_slot: slot,
            slot,
            travel_time_s: None,
            estimated_s: f64::NAN,
            hops: s.hops,
            at_ms: crate::api::now_ms(),
        };
        self.emit(room, CellEvent::TripEnded(ended));
        tracing::info!(vehicle, session = %s.session, "suspended trip ended as interrupted");
    }

    /// Ends the suspended sessions whose window has passed (each with room for its end; while
    /// the durable queue is full the rest wait for the next sweep); returns how many.
    pub fn sweep_suspended(&self, now: Instant) -> usize {
        let mut due: Vec<(String, Suspended)> = self
            .0
            .expired
            .lock()
            .map(|mut e| std::mem::take(&mut *e))
            .unwrap_or_default();
        let late: Vec<String> = self
            .0
            .suspended
            .iter()
            .filter(|e| e.until <= now)
            .map(|e| e.key().clone())
            .collect();
        for id in late {
            if let Some(p) = self.0.suspended.remove_if(&id, |_, s| s.until <= now) {
                due.push(p);
            }
        }
        let mut ended = 0;
        while let Some((vehicle, s)) = due.pop() {
            let Ok(mut room) = self.0.bus.try_reserve() else {
                due.push((vehicle, s));
                break;
            };
            self.end_session(&mut room, &vehicle, &s);
            ended += 1;
        }
        for (vehicle, s) in due {
            self.expire(vehicle, s);
        }
        ended
    }

    /// Resumes `id`'s suspended session `session`, the vehicle standing at `at` (see the
    /// module docs).
    pub fn resume(
        &self,
        id: &str,
        session: &str,
        at: Position,
        caller: &Caller,
    ) -> Result<Resumed, CellError> {
        self.credentialed("Resume", caller)?;
        let gone = || {
            CellError::NotFound(format!(
                "vehicle {id:?} has no suspended session {session:?} (unknown, or past the resume window): attach anew"
            ))
        };
        let s = match self.0.suspended.get(id) {
            Some(s) if &*s.session == session && s.until > Instant::now() => s.clone(),
            _ => return Err(gone()),
        };
        if !caller.may_speak_for(id) {
            return Err(self.deny(
                "Resume",
                Denial::Certificate,
                format!("the client certificate does not name vehicle {id:?}"),
            ));
        }
        if !caller.token.as_ref().is_some_and(|t| t.matches(&s.token)) {
            return Err(self.deny(
                "Resume",
                Denial::WrongToken,
                format!("the session token is not that of vehicle {id:?}'s session"),
            ));
        }
        // Claimed under the map: a concurrent resume of the same session finds it gone.
        let Some((_, s)) = self
            .0
            .suspended
            .remove_if(id, |_, x| &*x.session == session)
        else {
            return Err(gone());
        };
        let slot_ms = self.0.cfg.slot_ms;
        let driven_ms = (crate::api::now_ms() - s.attached_at_ms).max(0) as f64;
        let credit_slots = (driven_ms * self.0.cfg.time_scale / slot_ms) as u64;
        let entered = self.enter(Entering {
            method: "Resume",
            id,
            origin: s.origin,
            destination: s.destination,
            session: s.session.clone(),
            token: s.token,
            at,
            credit_slots,
            hops: s.hops,
            aoi_slots: None,
            attached_at_ms: s.attached_at_ms,
            caller,
        });
        let (index, now, vehicle, c) = match entered {
            Ok(x) => x,
            Err(e) => {
                // Refused (a limit, shutdown): the session stays resumable.
                self.0.suspended.insert(id.to_owned(), s);
                return Err(e);
            }
        };
        self.emit(
            &mut super::Room::default(),
            CellEvent::TripResumed {
                session: s.session.clone(),
                vehicle: Arc::clone(&vehicle),
                index,
                slot: now,
            },
        );
        drop(c);
        tracing::info!(vehicle = %id, session, "trip resumed after a restart");
        Ok(Resumed {
            session_id: s.session.to_string(),
            vehicle_index: index.0,
            current_slot: now,
            hops: s.hops,
        })
    }
}
