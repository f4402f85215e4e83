//! The cell's one ordered stream of typed events, and how it reaches its subscribers.
//!
//! Every change the cell makes is told once, as a [`CellEvent`], by the operation that made
//! it, while that operation still holds the cell mutex: the stream's order is the order of
//! the changes. Three kinds of subscriber hear it, each in the way it can afford:
//!
//! - **Observers** run inline, synchronously, on every event (they must be cheap and never
//!   block): the Prometheus metrics (the only counters there are) and the dashboard's trip
//!   statistics.
//! - **The durable subscriber** (persistence, when the server has a database) gets the
//!   events it keeps ([`CellEvent::is_durable`]) through a bounded queue. An operation that
//!   may emit one first takes [`Room`] in that queue, *before* it changes the cell and without
//!   waiting: a vehicle's call is never held up by the database. When there is none, a call
//!   that would start or end a trip is refused and changes nothing; a decision is answered
//!   and its record counted lost ([`Bus::try_reserve`], `crate::server::durability`). Room
//!   may carry a [`CommitAck`], answered once the event's row has committed.
//! - **Live subscribers** (the dashboard's frames, the `Clock` streams, the health) get the
//!   slots' ends through a broadcast channel — the part of the stream they need, so that they
//!   are not woken by every report; one that falls behind skips ahead. Closing the cell drops
//!   the channel's sender, which ends every live subscription.

use super::super::metrics::RefusalReason;
use super::super::policy::Fallback;
use crate::model::{IntersectionId, LinkId, VehicleId};
use crate::store::{CommitAck, NotCommitted, PolicyVersion, TripOutcome};
use std::sync::{Arc, Mutex, MutexGuard};
use tokio::sync::mpsc::error::TrySendError;
use tokio::sync::{broadcast, mpsc, oneshot};

/// One thing that happened in the cell.
#[derive(Clone, Debug, PartialEq)]
pub enum CellEvent {
    /// A vehicle attached: its trip began.
    TripStarted(TripStarted),
    /// A vehicle resumed, after a restart, the trip the last run left open.
    TripResumed {
        session: Arc<str>,
        vehicle: Arc<str>,
        index: VehicleId,
        slot: u64,
    },
    /// A report was accepted (the vehicle's AoI was reset).
    ReportAccepted {
        vehicle: Arc<str>,
        index: VehicleId,
        slot: u64,
    },
    /// A report from an attached vehicle was refused, and why (nothing changed).
    ReportRefused {
        vehicle: Arc<str>,
        reason: RefusalReason,
    },
    /// A vehicle call was refused for its credential or a limit (nothing changed).
    CallRefused {
        method: &'static str,
        reason: Denial,
    },
    /// A next hop was decided.
    HopDecided(HopDecided),
    /// A trip ended (arrival, detach, silence, shutdown).
    TripEnded(TripEnded),
    /// The policy answering next hops at start-up (the durable subscriber's first event).
    PolicyLoaded(PolicyVersion),
    /// The next-hop policy was swapped.
    PolicySwapped {
        /// The name of the policy that stopped answering.
        old: String,
        at_ms: i64,
        new: PolicyVersion,
    },
    /// A slot's work is done: its grants were made and pushed.
    SlotEnded(SlotEnded),
    /// The slot's estimates say a road has slowed (`model::watch`): an incident, as the BS
    /// sees it.
    RoadSlowed(super::watch::SlowedRoad),
    /// A slowed road's estimates are back under the clear threshold.
    RoadCleared(super::watch::ClearedRoad),
    /// Another cell took over a vehicle this cell redirected to it: its trip goes on there
    /// (this cell's segment of it ended).
    HandedOut(Handover),
    /// This cell took over a vehicle another cell redirected here (its trip goes on).
    HandedIn(Handover),
    /// A handover did not happen, and why: the vehicle stays with the cell it was with.
    HandoverFailed {
        /// `out` (this cell redirected it) or `in` (a `Resume` here was refused).
        direction: &'static str,
        reason: &'static str,
    },
}

/// A vehicle's session moving between two cells of a city.
#[derive(Clone, Debug, PartialEq)]
pub struct Handover {
    pub session: Arc<str>,
    pub vehicle: Arc<str>,
    pub from: u32,
    pub to: u32,
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    /// When the trip began (ms since the Unix epoch).
    pub attached_at_ms: i64,
    /// Next hops answered on the trip so far.
    pub hops: u32,
    /// The digest of the session's token (the trip's row keeps it, so it can be resumed).
    pub token: crate::server::identity::TokenDigest,
    /// Redirect sent → taken at the target (s; wall clocks of two cells).
    pub latency_s: f64,
    pub at_ms: i64,
    /// Taken from a cell that died (no redirect: the vehicle re-homed by itself).
    pub rehomed: bool,
}

/// Why a vehicle call was refused before it could change anything (the `reason` label of
/// `agdrp_calls_refused_total`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Denial {
    /// No session token (UNAUTHENTICATED).
    MissingToken,
    /// A token that is not this vehicle's current session's (PERMISSION_DENIED).
    WrongToken,
    /// The client certificate does not name the vehicle (PERMISSION_DENIED).
    Certificate,
    /// An admission limit (RESOURCE_EXHAUSTED).
    Admission(super::admission::Refusal),
    /// The durable queue is full: the call's record would have nowhere to go (UNAVAILABLE).
    StoreBehind,
}

impl Denial {
    pub const ALL: [Denial; 7] = [
        Denial::MissingToken,
        Denial::WrongToken,
        Denial::Certificate,
        Denial::Admission(super::admission::Refusal::CellFull),
        Denial::Admission(super::admission::Refusal::PeerFull),
        Denial::Admission(super::admission::Refusal::PeerRate),
        Denial::StoreBehind,
    ];

    /// The label value.
    pub fn label(self) -> &'static str {
        match self {
            Denial::MissingToken => "missing_token",
            Denial::WrongToken => "wrong_token",
            Denial::Certificate => "certificate",
            Denial::Admission(r) => r.label(),
            Denial::StoreBehind => "store_behind",
        }
    }
}

/// A trip's start.
#[derive(Clone, Debug, PartialEq)]
pub struct TripStarted {
    pub session: Arc<str>,
    pub vehicle: Arc<str>,
    pub index: VehicleId,
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    /// The slot it attached in (its travel time counts from here).
    pub slot: u64,
    /// The digest of the session's token (kept so that the trip can be resumed).
    pub token: crate::server::identity::TokenDigest,
    pub at_ms: i64,
}

/// A next-hop decision.
#[derive(Clone, Debug, PartialEq)]
pub struct HopDecided {
    pub session: Arc<str>,
    pub vehicle: Arc<str>,
    pub slot: u64,
    pub at: IntersectionId,
    pub link: LinkId,
    /// The BS's T̂ of the chosen link, and its standard deviation (s).
    pub estimated_link_s: f64,
    pub uncertainty_s: f64,
    /// T̂ shortest-path cost from the next intersection to the destination (s).
    pub estimated_remaining_s: f64,
    /// The policy that decided (the fallback router's name when it stood in).
    pub policy: String,
    /// Why the learned policy did not decide, if it was asked and could not.
    pub fallback: Option<Fallback>,
    /// From the start of the call to the decision, inside the cell.
    pub latency_us: u64,
    pub at_ms: i64,
}

/// A trip's end, with everything known of it.
#[derive(Clone, Debug, PartialEq)]
pub struct TripEnded {
    pub session: Arc<str>,
    pub vehicle: Arc<str>,
    pub outcome: TripOutcome,
    /// The slot it attached in and the slot it left in.
    pub attached_slot: u64,
    pub slot: u64,
    /// Model time from the attach slot to the arrival slot (arrivals only).
    pub travel_time_s: Option<f64>,
    /// The BS's T̂ shortest-path cost from origin to destination when it attached (s).
    pub estimated_s: f64,
    /// Next hops answered on this trip.
    pub hops: u32,
    pub at_ms: i64,
}

/// The end of a slot.
#[derive(Clone, Debug, PartialEq)]
pub struct SlotEnded {
    pub slot: u64,
    /// RBs granted this slot.
    pub grants: u32,
    /// Grants not pushed because the vehicle's stream was full.
    pub dropped: u32,
    /// The scheduler broke C1/C2, and this slot granted nothing.
    pub grant_error: bool,
    /// The link estimates the slot was scheduled and routed on (shared, not copied).
    pub estimates: Arc<Vec<crate::model::LinkEstimate>>,
    /// The roads slowed at the end of the slot, by id (shared; a new list only on a change).
    pub slowed_roads: Arc<Vec<u32>>,
}

impl CellEvent {
    /// Whether persistence keeps it (trips, decisions, policy versions).
    pub fn is_durable(&self) -> bool {
        matches!(
            self,
            CellEvent::TripStarted(_)
                | CellEvent::HopDecided(_)
                | CellEvent::TripEnded(_)
                | CellEvent::PolicyLoaded(_)
                | CellEvent::PolicySwapped { .. }
                | CellEvent::HandedOut(_)
                | CellEvent::HandedIn(_)
        )
    }
}

/// A subscriber called inline on every event (cheap, never blocking).
pub trait Observer: Send + Sync {
    fn observe(&self, event: &CellEvent);
}

/// A durable event on its way to persistence, with whoever waits for its row's commit.
#[derive(Debug)]
pub struct Durable {
    pub event: CellEvent,
    pub ack: Option<CommitAck>,
}

/// Told of a durable event that found the queue full and was not kept (persistence counts it
/// in `agdrp_store_lost_total`).
pub type OnLost = Arc<dyn Fn(&CellEvent) + Send + Sync>;

/// Room for one durable event, reserved in the durable subscriber's queue (empty without
/// one). Unused room is given back when this is dropped. Every operation emits at most one
/// durable event, so nobody ever holds room while waiting for more (which could deadlock a
/// full queue).
#[derive(Default)]
pub struct Room {
    permit: Option<mpsc::OwnedPermit<Durable>>,
    ack: Option<CommitAck>,
    /// Where the commit of the event this room carries will be told (see [`Room::want_ack`]).
    committed: Option<oneshot::Receiver<Result<(), NotCommitted>>>,
}

impl Room {
    /// Whether this holds room in a durable queue (false without a database).
    pub fn is_reserved(&self) -> bool {
        self.permit.is_some()
    }

    /// Asks to be told when the event this room carries has committed (nothing without a
    /// database: there is nothing to wait for); [`Room::take_committed`] gives the answer's
    /// receiver. Asked only by the operation that emits the event it waits for.
    pub fn want_ack(&mut self) {
        if self.permit.is_some() {
            let (tx, rx) = oneshot::channel();
            self.ack = Some(tx);
            self.committed = Some(rx);
        }
    }

    /// The receiver of the commit [`Room::want_ack`] asked for, if it was and the event went
    /// out (an acknowledgement still here was never sent: nothing to wait for).
    pub fn take_committed(&mut self) -> Option<oneshot::Receiver<Result<(), NotCommitted>>> {
        if self.ack.take().is_some() {
            self.committed = None;
        }
        self.committed.take()
    }
}

/// The durable queue is full: the event a call would make has nowhere to go.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QueueFull;

struct DurableTx {
    tx: mpsc::Sender<Durable>,
    lost: OnLost,
}

/// Slot ends the live channel holds for a subscriber that has not read them.
pub const SLOTS_CAPACITY: usize = 256;

/// Locks `m`, taking the value over from a holder that panicked (every critical section here
/// is a single take, clone or send, which leaves nothing half done).
fn locked<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Where the cell's events go.
pub(super) struct Bus {
    observers: Vec<Arc<dyn Observer>>,
    durable: Mutex<Option<DurableTx>>,
    slots: Mutex<Option<broadcast::Sender<SlotEnded>>>,
}

impl Bus {
    pub fn new(observers: Vec<Arc<dyn Observer>>) -> Self {
        Bus {
            observers,
            durable: Mutex::new(None),
            slots: Mutex::new(Some(broadcast::channel(SLOTS_CAPACITY).0)),
        }
    }

    fn durable_sender(&self) -> Option<mpsc::Sender<Durable>> {
        locked(&self.durable).as_ref().map(|d| d.tx.clone())
    }

    /// Durable events in the queue now, or reserved for (0 without a database).
    pub fn durable_depth(&self) -> usize {
        locked(&self.durable)
            .as_ref()
            .map_or(0, |d| d.tx.max_capacity() - d.tx.capacity())
    }

    /// Whether the durable queue is open.
    pub fn has_durable(&self) -> bool {
        locked(&self.durable).is_some()
    }

    /// Opens the durable queue (one subscriber at most), telling `lost` of every durable
    /// event that finds it full; None if one is open already.
    pub fn subscribe_durable(
        &self,
        capacity: usize,
        lost: OnLost,
    ) -> Option<mpsc::Receiver<Durable>> {
        let mut g = locked(&self.durable);
        if g.is_some() {
            return None;
        }
        let (tx, rx) = mpsc::channel(capacity.max(2));
        *g = Some(DurableTx { tx, lost });
        Some(rx)
    }

    /// Drops the durable queue's sender: its subscriber ends once the room reserved in it is
    /// used or given back.
    pub fn close_durable(&self) {
        locked(&self.durable).take();
    }

    /// The slots' ends (None once the cell has closed).
    pub fn subscribe_slots(&self) -> Option<broadcast::Receiver<SlotEnded>> {
        locked(&self.slots)
            .as_ref()
            .map(broadcast::Sender::subscribe)
    }

    /// Ends every live subscription.
    pub fn close_live(&self) {
        locked(&self.slots).take();
    }

    /// Waits for room for one durable event (at once without a durable subscriber): for the
    /// server's own work (shutdown), never for a vehicle's call.
    pub async fn reserve(&self) -> Room {
        let Some(tx) = self.durable_sender() else {
            return Room::default();
        };
        // An error: the subscriber is gone, there is nothing to keep room in.
        Room {
            permit: tx.reserve_owned().await.ok(),
            ..Room::default()
        }
    }

    /// Room for one durable event if the queue has it now (empty room without a durable
    /// subscriber, or once it is gone).
    pub fn try_reserve(&self) -> Result<Room, QueueFull> {
        let Some(tx) = self.durable_sender() else {
            return Ok(Room::default());
        };
        match tx.try_reserve_owned() {
            Ok(p) => Ok(Room {
                permit: Some(p),
                ..Room::default()
            }),
            Err(TrySendError::Full(_)) => Err(QueueFull),
            Err(TrySendError::Closed(_)) => Ok(Room::default()),
        }
    }

    /// Tells every subscriber. A durable event goes into `room`; without room reserved it is
    /// offered to the queue, and if the queue is full it is not kept and told to the
    /// subscriber's `lost` (a decision that found no room: counted, never silent).
    pub fn emit(&self, room: &mut Room, event: CellEvent) {
        for o in &self.observers {
            o.observe(&event);
        }
        if let CellEvent::SlotEnded(end) = &event {
            if let Some(tx) = locked(&self.slots).as_ref() {
                // No subscriber is not an error.
                let _ = tx.send(end.clone());
            }
        }
        if event.is_durable() {
            self.keep(room, event);
        }
    }

    fn keep(&self, room: &mut Room, event: CellEvent) {
        let ack = room.ack.take();
        if let Some(permit) = room.permit.take() {
            permit.send(Durable { event, ack });
            return;
        }
        let (tx, lost) = match locked(&self.durable).as_ref() {
            Some(d) => (d.tx.clone(), d.lost.clone()),
            None => return,
        };
        if let Err(e) = tx.try_send(Durable { event, ack }) {
            let (TrySendError::Full(d) | TrySendError::Closed(d)) = e;
            lost(&d.event);
        }
    }
}
