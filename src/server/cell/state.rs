//! What the cell keeps: the vehicles' entries and everything behind the cell mutex.
//!
//! Vehicles live in a `DashMap<String, VehicleEntry>`; everything the model owns — the
//! [`BsView`], the scheduler and router, the grants of the last few slots and each vehicle's
//! grant stream — sits in one [`Cell`] behind a `std::sync::Mutex`, held only for short
//! synchronous sections and never across an `.await`. Lock order is always vehicle entry →
//! cell (the slot tick takes only the cell), so no two operations can deadlock. Nothing
//! outside `server::cell` sees these types.

use crate::model::radio::GrantChecker;
use crate::model::{
    BsView, Grant, IntersectionId, LinkEstimate, LinkId, Network, Position, VehicleId,
};
use crate::policy::decode::SlotDecoder;
use crate::policy::encoding::Encoder;
use crate::policy::{NextHop, Router, Scheduler};
use crate::server::identity::TokenDigest;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::mpsc;

/// One grant as the vehicle's stream carries it, or (its last message) a redirect.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlotGrant {
    pub slot: u64,
    pub rb: u32,
    /// The vehicle's AoI at that slot.
    pub aoi_slots: u64,
    /// Set when this is no grant but the vehicle's handover to another cell.
    pub redirect: Option<Arc<Redirect>>,
}

/// Where a vehicle is handed over to (the `Redirect` of its grants stream).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Redirect {
    pub cell: u32,
    pub grpc_address: String,
    /// The one-time handover token (only its digest is kept, in the sessions record).
    pub handover_token: String,
    pub session_id: String,
    pub timeout_ms: u32,
}

/// What the cell keeps per attached vehicle (the model keeps the rest, by `index`).
#[derive(Clone, Debug)]
pub(super) struct VehicleEntry {
    pub id: Arc<str>,
    pub index: VehicleId,
    pub destination: IntersectionId,
    /// The attachment's session id (the trip's key in the database).
    pub session: Arc<str>,
    /// The slot it attached in (its trip's travel time counts from here).
    pub attached_slot: u64,
    /// Slots of the trip driven before this attachment (a trip resumed after a restart).
    pub credit_slots: u64,
    /// T̂ shortest-path cost from origin to destination when it attached (s).
    pub estimated_s: f64,
    /// Next hops answered on this trip.
    pub hops: u32,
    pub last_seq: Option<u64>,
    /// The last call that carried its own credential (whatever the answer).
    pub last_heard: Instant,
    /// The digest of the session's token (the token itself is never kept).
    pub token: TokenDigest,
    /// The address it attached from (its share of the per-peer limits).
    pub peer: Option<std::net::IpAddr>,
    /// Its last accepted position and the slot it was accepted in (at attach: the origin).
    pub fix: (Position, u64),
    /// The speed its last accepted report gave (m/s; 0 until one).
    pub speed_mps: f64,
    /// When its trip began (ms since the Unix epoch), on whichever cell it attached to.
    pub attached_at_ms: i64,
    /// The cell it is being handed over to, and that cell's address: until the handover ends
    /// this cell answers its calls with FAILED_PRECONDITION.
    pub handing: Option<(u32, Arc<str>)>,
}

/// A trip left open by the last run, which its vehicle may resume (`Resume`) until `until`.
#[derive(Clone, Debug)]
pub(super) struct Suspended {
    pub session: Arc<str>,
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    pub token: TokenDigest,
    pub attached_at_ms: i64,
    pub hops: u32,
    pub until: Instant,
}

/// A grant slot of the last few slots: who holds each RB and whether it was reported on.
pub(super) type GrantRow = Vec<(Option<VehicleId>, bool)>;

/// Everything behind the cell mutex.
pub(super) struct Cell {
    pub bs: BsView,
    pub scheduler: Box<dyn Scheduler>,
    pub router: Box<dyn Router>,
    pub checker: GrantChecker,
    pub grants: Vec<Grant>,
    pub hops: Vec<NextHop>,
    /// The BS link estimates of the current slot (refreshed by every tick; shared with readers
    /// such as the dashboard, so a refresh copies only while one still holds the last slot's).
    pub estimates: Arc<Vec<LinkEstimate>>,
    /// Next-hop decoding on `estimates` (begun by every refresh): a learned policy's residual
    /// costs and the T̂ rest-of-route estimate, one Dijkstra per destination and slot — the
    /// same `policy::decode` path the simulator decodes with.
    pub decoder: SlotDecoder,
    /// Encodes a decision for a learned policy (refreshed with `estimates` every tick).
    pub encoder: Encoder,
    /// Grants of slots `current − grace ..= current`, oldest first.
    pub recent: VecDeque<(u64, GrantRow)>,
    /// Each vehicle index's grant stream, if it has one open.
    pub streams: Vec<Option<mpsc::Sender<SlotGrant>>>,
    /// Per vehicle index: grants left unused in a row (reset by an accepted report).
    pub unused: Vec<u32>,
    /// Per vehicle index: whether this attachment has had a report accepted.
    pub reported: Vec<bool>,
    /// Per vehicle index: grants that expired unused while its grant stream was open (it was
    /// told of them), since it attached.
    pub ignored: Vec<u32>,
    /// Per vehicle index: the slots of its grants in the last 64 (a late report on one of
    /// them is recognised as genuine).
    pub granted_at: Vec<GrantHistory>,
    /// Per vehicle index: when it first ignored a grant (None: it has not).
    pub first_ignored: Vec<Option<std::time::Instant>>,
    /// Vehicles that never reported and left too many grants unused (detached by the sweep).
    pub unresponsive: Vec<VehicleId>,
    /// Records of departed vehicles and the slot they left, oldest first (reused by attach).
    pub free: VecDeque<(VehicleId, u64)>,
    pub started: bool,
    pub closed: bool,
    /// The roads its estimates say have slowed (`super::watch`).
    pub watch: super::watch::Watch,
    /// The other cells' estimates, when this cell is one of a city (`server::cluster`).
    pub remote: Option<crate::server::cluster::remote::RemoteFeed>,
}

impl Cell {
    /// Takes the BS's link estimates for the slot and resets everything derived from them.
    pub fn refresh_estimates(&mut self, net: &Network) {
        estimate_all(
            &self.bs,
            self.remote.as_ref(),
            net,
            Arc::make_mut(&mut self.estimates),
        );
        self.encoder.refresh_from(&self.estimates);
        let slot_s = self.bs.config().slot_s;
        self.decoder.begin_slot(net, &self.estimates, slot_s);
    }

    /// Every link's estimate now: the BS's own, with the other cells' newest over their roads
    /// when this cell is one of a city.
    pub fn estimate_all(&self, net: &Network, out: &mut Vec<LinkEstimate>) {
        estimate_all(&self.bs, self.remote.as_ref(), net, out);
    }

    /// Estimates now if no slot has run yet (a call before the first tick).
    pub fn ensure_estimates(&mut self, net: &Network) {
        if self.estimates.len() != net.num_links() {
            self.refresh_estimates(net);
        }
    }

    /// T̂ shortest-path cost from `from` (arrived at by `came`) to `to` on this slot's estimates (s).
    pub fn cost_to_go(
        &mut self,
        net: &Network,
        from: IntersectionId,
        came: Option<LinkId>,
        to: IntersectionId,
    ) -> f64 {
        self.ensure_estimates(net);
        self.decoder.travel_time_to_go(net, from, came, to)
    }
}

/// [`Cell::estimate_all`] on the cell's parts (so a refresh can write into its own estimates).
fn estimate_all(
    bs: &BsView,
    remote: Option<&crate::server::cluster::remote::RemoteFeed>,
    net: &Network,
    out: &mut Vec<LinkEstimate>,
) {
    bs.estimate_all(net, out);
    if let Some(feed) = remote {
        let now = crate::server::cluster::remote::unix_ms();
        feed.overlay(out, bs.config().slot_s, now);
    }
}

/// Which of the last 64 slots a vehicle was granted an RB in: bit k is slot `newest − k`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct GrantHistory {
    bits: u64,
    newest: u64,
}

impl GrantHistory {
    /// Records a grant in `slot` (slots only move forward).
    pub fn mark(&mut self, slot: u64) {
        if slot > self.newest || self.bits == 0 {
            let shift = slot.saturating_sub(self.newest);
            self.bits = if shift >= 64 { 0 } else { self.bits << shift };
            self.newest = slot;
        }
        if let Some(k) = self.newest.checked_sub(slot).filter(|&k| k < 64) {
            self.bits |= 1 << k;
        }
    }

    /// The slot of its last grant, if any.
    pub fn last(&self) -> Option<u64> {
        (self.bits != 0).then_some(self.newest)
    }

    /// Whether it was granted an RB in `slot` (within the last 64 recorded).
    pub fn held(&self, slot: u64) -> bool {
        self.newest
            .checked_sub(slot)
            .filter(|&k| k < 64)
            .is_some_and(|k| self.bits >> k & 1 == 1)
    }
}

#[cfg(test)]
mod tests {
    use super::GrantHistory;

    #[test]
    fn a_grant_history_remembers_the_last_64_slots_and_nothing_older() {
        let mut h = GrantHistory::default();
        for s in [3u64, 10, 70] {
            h.mark(s);
        }
        assert!(h.held(70) && h.held(10) && !h.held(3), "3 is 67 slots old");
        assert!(!h.held(11) && !h.held(71));
        h.mark(200);
        assert!(h.held(200) && !h.held(70));
    }
}
