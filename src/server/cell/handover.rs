//! Handover: a vehicle whose route takes it onto another cell's road moves to that cell with
//! its session, trip, credential and AoI (docs/CLUSTER.md "Handover"; 3GPP TS 23.286's
//! service continuity between V2X application servers, ETSI MEC 021's application mobility).
//!
//! Out, at the source ([`CellHandle::hand_over`], spawned by the next hop that sent the vehicle
//! onto the target's road, which marked it *handing*: from then its calls here are answered
//! FAILED_PRECONDITION naming the target):
//! 1. write its session record `handing` to the target by compare-and-swap
//!    ([`crate::server::cluster::sessions`]), with the digest of a fresh one-time handover token;
//! 2. push a `Redirect` (the target's address, the token) as the last message of its grants
//!    stream;
//! 3. read the record until the target owns it — then let the vehicle go (its segment here
//!    ends, not its trip: `HandedOut`) — or, past the handover timeout, take it back by
//!    compare-and-swap and serve it again. Whichever of the target's take and the source's
//!    take-back comes first wins; the other's swap fails.
//!
//! In, at the target ([`CellHandle::take_over`], the vehicle's `Resume` with the handover
//! token): check both tokens against the record, take it (`owned` here) by compare-and-swap,
//! and register the vehicle where it says it stands with the AoI it had, its trip's time
//! driven and its hops (`HandedIn`). A vehicle is never served by two cells; it is served by
//! none for at most the handover timeout.

use super::attach::Entering;
use super::events::{CellEvent, Denial, Handover, Room};
use super::resume::Resumed;
use super::state::{Redirect, SlotGrant};
use super::CellHandle;
use crate::model::{LinkId, Position};
use crate::server::cluster::sessions::{self, SessionError, SessionRecord, SessionState};
use crate::server::config::CellError;
use crate::server::identity::{Caller, SessionToken, TokenDigest};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often the source reads the record while it waits for the target.
const POLL: Duration = Duration::from_millis(10);
/// How long the source keeps trying to reach the sessions bucket past the timeout before it
/// keeps the vehicle anyway (while NATS is away neither cell can change the record).
const UNREACHABLE_GRACE: Duration = Duration::from_secs(10);

/// Why a handover out did not happen (the `outcome` label).
type Reason = &'static str;

/// What the source found when it read the record.
enum Seen {
    Taken,
    Waiting(u64),
    Kept,
}

impl CellHandle {
    /// Where a vehicle sent onto `link` must be handed over to (None: it stays here).
    pub(super) fn handover_for(&self, link: LinkId) -> Option<(u32, Arc<str>)> {
        let (to, addr) = self.cluster()?.handover_target(link)?;
        Some((to, addr.into()))
    }

    /// Hands `id` (session `session`, marked handing) over to cell `to` at `addr` (see the
    /// module docs); on any failure the vehicle stays here and is served again.
    pub(super) async fn hand_over(self, id: Arc<str>, session: Arc<str>, to: u32, addr: Arc<str>) {
        match self.hand_over_in(&id, &session, to, &addr).await {
            Ok(()) => tracing::debug!(vehicle = %id, to, "handed over"),
            Err(reason) => {
                if let Some(mut e) = self.0.vehicles.get_mut(&*id) {
                    if e.session == session {
                        e.handing = None;
                    }
                }
                self.emit(
                    &mut Room::default(),
                    CellEvent::HandoverFailed {
                        direction: "out",
                        reason,
                    },
                );
                tracing::info!(vehicle = %id, to, reason, "handover did not happen; the vehicle stays");
            }
        }
    }

    async fn hand_over_in(
        &self,
        id: &str,
        session: &Arc<str>,
        to: u32,
        addr: &str,
    ) -> Result<(), Reason> {
        let cluster = self.cluster().ok_or("nats")?;
        let me = cluster.config().cell;
        let timeout = cluster.config().handover_timeout;
        let store = cluster.sessions().ok_or("nats")?;
        let token = SessionToken::generate().map_err(|_| "nats")?;
        let (mut rec, stream) = {
            let Some(e) = self.0.vehicles.get(id).filter(|e| &e.session == session) else {
                return Ok(()); // gone meanwhile (it arrived or was detached): nothing to hand
            };
            let (owned, stream) = self.record_of(&e).map_err(|_| "nats")?;
            let rec = SessionRecord {
                handover_sha256: Some(token.digest().to_hex()),
                state: SessionState::Handing,
                owner: to,
                from: me,
                redirected_at_ms: crate::api::now_ms(),
                ..owned
            };
            (rec, stream)
        };
        let stream = stream.ok_or("no_stream")?;
        // 1. The record, handing, on the revision this cell holds (or a stale session's).
        let revision = match sessions::load(&store, id).await.map_err(|_| "nats")? {
            None => None,
            Some((r, rev)) if r.session != rec.session => Some(rev),
            Some((r, rev)) if r.owner == me && r.state == SessionState::Owned => Some(rev),
            Some(_) => return Err("conflict"),
        };
        let mut revision = sessions::swap(&store, &rec, revision)
            .await
            .map_err(|e| match e {
                SessionError::Conflict { .. } => "conflict",
                _ => "nats",
            })?;
        // 2. The redirect, as the stream's last message.
        let redirect = SlotGrant {
            slot: 0,
            rb: 0,
            aoi_slots: rec.aoi_slots,
            redirect: Some(Arc::new(Redirect {
                cell: to,
                grpc_address: addr.to_owned(),
                handover_token: token.expose().to_owned(),
                session_id: rec.session.clone(),
                timeout_ms: u32::try_from(timeout.as_millis()).unwrap_or(u32::MAX),
            })),
        };
        let sent = tokio::time::timeout(POLL * 10, stream.send(redirect)).await;
        let deadline = Instant::now() + timeout;
        if !matches!(sent, Ok(Ok(()))) {
            // Nobody to tell: take the record back at once (the target cannot have it).
            return match self.reclaim(&store, &mut rec, revision, me).await {
                Seen::Taken => self.release(id, session, to),
                _ => Err("no_stream"),
            };
        }
        // 3. Wait for the target, or take it back.
        loop {
            tokio::time::sleep(POLL).await;
            let now = Instant::now();
            match self.seen(&store, &rec, to).await {
                Some(Seen::Taken) => return self.release(id, session, to),
                Some(Seen::Kept) => return Err("conflict"),
                Some(Seen::Waiting(rev)) => revision = rev,
                None if now < deadline + UNREACHABLE_GRACE => continue,
                None => return Err("nats"),
            }
            if now >= deadline {
                match self.reclaim(&store, &mut rec, revision, me).await {
                    Seen::Taken => return self.release(id, session, to),
                    Seen::Kept => return Err("timeout"),
                    Seen::Waiting(_) if now < deadline + UNREACHABLE_GRACE => continue,
                    Seen::Waiting(_) => return Err("nats"),
                }
            }
        }
    }

    /// The record as it stands: taken by `to`, still waiting for it (its revision), or no
    /// longer this handover's (None: the bucket did not answer).
    async fn seen(
        &self,
        store: &async_nats::jetstream::kv::Store,
        rec: &SessionRecord,
        to: u32,
    ) -> Option<Seen> {
        let (r, rev) = match sessions::load(store, &rec.vehicle).await {
            Ok(Some(x)) => x,
            Ok(None) => return Some(Seen::Kept),
            Err(_) => return None,
        };
        if r.session != rec.session {
            return Some(Seen::Kept);
        }
        Some(match (r.state, r.owner) {
            (SessionState::Owned, o) if o == to => Seen::Taken,
            (SessionState::Handing, o) if o == to => Seen::Waiting(rev),
            _ => Seen::Kept,
        })
    }

    /// Takes the record back (owned here) on `revision`: Kept when it did, Taken when the
    /// target had taken it first, Waiting when the bucket did not answer.
    async fn reclaim(
        &self,
        store: &async_nats::jetstream::kv::Store,
        rec: &mut SessionRecord,
        revision: u64,
        me: u32,
    ) -> Seen {
        let to = rec.owner;
        let back = SessionRecord {
            state: SessionState::Owned,
            owner: me,
            handover_sha256: None,
            ..rec.clone()
        };
        match sessions::swap(store, &back, Some(revision)).await {
            Ok(_) => Seen::Kept,
            Err(SessionError::Conflict { .. }) => match self.seen(store, rec, to).await {
                Some(Seen::Taken) => Seen::Taken,
                Some(Seen::Kept) => Seen::Kept,
                _ => Seen::Waiting(revision),
            },
            Err(_) => Seen::Waiting(revision),
        }
    }

    /// The target took `id`: it leaves this cell (its segment here ends, not its trip).
    fn release(&self, id: &str, session: &Arc<str>, to: u32) -> Result<(), Reason> {
        let Some((_, e)) = self.0.vehicles.remove_if(id, |_, e| &e.session == session) else {
            return Ok(());
        };
        let mut room = self.room_if_any();
        let Ok(mut c) = self.cell() else {
            return Ok(());
        };
        let b = c.bs.vehicle(e.index);
        let (origin, destination) = (b.origin, e.destination);
        self.unregister(&mut c, &e);
        let me = self.cluster().map_or(0, |k| k.config().cell);
        let out = Handover {
            session: e.session.clone(),
            vehicle: e.id.clone(),
            from: me,
            to,
            origin,
            destination,
            attached_at_ms: e.attached_at_ms,
            hops: e.hops,
            token: e.token,
            latency_s: 0.0,
            at_ms: crate::api::now_ms(),
            rehomed: false,
        };
        self.emit(&mut room, CellEvent::HandedOut(out));
        Ok(())
    }

    /// A taken vehicle this cell could not admit: the handover is opened again (the record
    /// back as it was), so the source's timeout takes the vehicle back.
    async fn not_admitted(
        &self,
        store: &async_nats::jetstream::kv::Store,
        rec: &SessionRecord,
        taken: u64,
        e: CellError,
    ) -> CellError {
        let _ = sessions::swap(store, rec, Some(taken)).await;
        self.emit(
            &mut Room::default(),
            CellEvent::HandoverFailed {
                direction: "in",
                reason: "full",
            },
        );
        e
    }

    /// Takes over `id`'s session `session` from the cell that redirected it here, the vehicle
    /// standing at `at` and presenting the redirect's `handover` token (see the module docs).
    pub async fn take_over(
        &self,
        id: &str,
        session: &str,
        at: Position,
        handover: &TokenDigest,
        caller: &Caller,
    ) -> Result<Resumed, CellError> {
        self.credentialed("Resume", caller)?;
        let failed = |reason| {
            self.emit(
                &mut Room::default(),
                CellEvent::HandoverFailed {
                    direction: "in",
                    reason,
                },
            );
        };
        let not_open = || {
            CellError::FailedPrecondition(format!(
                "no handover of vehicle {id:?}'s session {session:?} is open to this cell (it timed out: the cell it was with serves it)"
            ))
        };
        let cluster = self.cluster().ok_or_else(|| {
            CellError::FailedPrecondition(
                "this server is no cell of a city: there is no handover to take".into(),
            )
        })?;
        let me = cluster.config().cell;
        let Some(store) = cluster.sessions() else {
            failed("nats");
            return Err(CellError::Unavailable);
        };
        if !caller.may_speak_for(id) {
            return Err(self.deny(
                "Resume",
                Denial::Certificate,
                format!("the client certificate does not name vehicle {id:?}"),
            ));
        }
        let (rec, revision) = match sessions::load(&store, id).await {
            Ok(Some(x)) => x,
            Ok(None) => {
                failed("refused");
                return Err(not_open());
            }
            Err(e) => {
                failed("nats");
                tracing::warn!(error = %e, "sessions bucket unreadable");
                return Err(CellError::Unavailable);
            }
        };
        if rec.session != session || rec.state != SessionState::Handing || rec.owner != me {
            failed("refused");
            return Err(not_open());
        }
        let token = caller.token.unwrap_or_else(|| TokenDigest::of(""));
        if !rec.token_matches(&token) || !rec.handover_matches(handover) {
            failed("refused");
            return Err(self.deny(
                "Resume",
                Denial::WrongToken,
                format!("the session or handover token is not that of vehicle {id:?}'s handover"),
            ));
        }
        let net = self.network();
        let (Some(origin), Some(destination)) = (
            net.intersection_by_name(&rec.origin),
            net.intersection_by_name(&rec.destination),
        ) else {
            failed("refused");
            return Err(CellError::FailedPrecondition(format!(
                "the session record of vehicle {id:?} names intersections this network lacks"
            )));
        };
        let mut room = self.room_for("Resume")?;
        // Take it: only one of this swap and the source's take-back succeeds.
        let owned = SessionRecord {
            state: SessionState::Owned,
            owner: me,
            handover_sha256: None,
            ..rec.clone()
        };
        let taken = match sessions::swap(&store, &owned, Some(revision)).await {
            Ok(rev) => rev,
            Err(SessionError::Conflict { .. }) => {
                failed("refused");
                return Err(not_open());
            }
            Err(e) => {
                failed("nats");
                tracing::warn!(error = %e, "sessions bucket: the handover could not be taken");
                return Err(CellError::Unavailable);
            }
        };
        let admitted = self.admit_handed(&mut room, id, (origin, destination), &rec, at, caller);
        match admitted {
            Ok(r) => Ok(r),
            Err(e) => {
                drop(room);
                Err(self.not_admitted(&store, &rec, taken, e).await)
            }
        }
    }

    /// Registers the taken vehicle (synchronous: the cell's lock never crosses an `.await`).
    fn admit_handed(
        &self,
        room: &mut Room,
        id: &str,
        (origin, destination): (crate::model::IntersectionId, crate::model::IntersectionId),
        rec: &SessionRecord,
        at: Position,
        caller: &Caller,
    ) -> Result<Resumed, CellError> {
        let me = self.cluster().map_or(0, |k| k.config().cell);
        let token = caller.token.unwrap_or_else(|| TokenDigest::of(""));
        let now_ms = crate::api::now_ms();
        let waited_ms = (now_ms - rec.redirected_at_ms).max(0) as f64;
        let waited_slots = (waited_ms * self.0.cfg.time_scale / self.0.cfg.slot_ms) as u64;
        let (index, slot, vehicle, c) = self.enter(Entering {
            method: "Resume",
            id,
            origin,
            destination,
            session: rec.session.as_str().into(),
            token,
            at,
            credit_slots: rec.driven_slots + waited_slots,
            hops: rec.hops,
            aoi_slots: Some(rec.aoi_slots + waited_slots),
            attached_at_ms: rec.attached_at_ms,
            caller,
        })?;
        let handed = Handover {
            session: rec.session.as_str().into(),
            vehicle,
            from: rec.from,
            to: me,
            origin,
            destination,
            attached_at_ms: rec.attached_at_ms,
            hops: rec.hops,
            token,
            latency_s: waited_ms / 1000.0,
            at_ms: now_ms,
            rehomed: false,
        };
        self.emit(room, CellEvent::HandedIn(handed));
        drop(c);
        tracing::debug!(vehicle = %id, from = rec.from, "taken over");
        Ok(Resumed {
            session_id: rec.session.clone(),
            vehicle_index: index.0,
            current_slot: slot,
            hops: rec.hops,
        })
    }
}
