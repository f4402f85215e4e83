//! Next hops: where a vehicle standing at an intersection goes next.
//!
//! A next hop is asked by a vehicle standing at an intersection the BS can believe it is at
//! (its last report, the end of the link it reported on, or the next hop it was given) and
//! answered by the learned policy when one is loaded ([`crate::server::policy`]: its direction
//! scores decoded as in the simulator; the analytic router stands in when it cannot answer in
//! time) or by the analytic router on a one-decision [`Observation`], with the BS's estimate of
//! the chosen link (this slot's estimates) and the T̂ shortest-path cost of the rest of the
//! route. Asked at its destination, the vehicle has arrived: its trip ends. The cell tells
//! `HopDecided` (or `TripEnded`).

use super::events::{CellEvent, HopDecided, Room};
use super::{describe, CellHandle};
use crate::agent::spec::EncodingKind;
use crate::api::convert;
use crate::model::{BsVehicle, IntersectionId, LinkId, Network, Position};
use crate::policy::{Decision, Observation};
use crate::server::config::CellError;
use crate::server::identity::Caller;
use crate::server::policy::Fallback;
use std::time::Instant;

/// A next-hop answer (`arrived`: the vehicle was at its destination and is now detached).
#[derive(Clone, Debug, PartialEq)]
pub struct Hop {
    pub arrived: bool,
    pub next: Option<(IntersectionId, LinkId)>,
    pub link_travel_time_s: f64,
    pub remaining_travel_time_s: f64,
    pub uncertainty_s: f64,
    /// The policy that decided (the fallback router's name when it stood in).
    pub policy: String,
    /// Why the learned policy did not decide, if it was asked and could not.
    pub fallback: Option<Fallback>,
    /// The slot it was decided in.
    pub slot: u64,
    /// When `arrived`: the trip's realised travel time (s), as the cell measured it.
    pub trip_travel_time_s: Option<f64>,
}

/// Where the BS can believe `v` stands at an intersection `at`: it last reported there, or on
/// a link that ends there, or the BS last told it to drive there (it need not report on the
/// way: a CV reports only on its grants).
fn plausibly_at(veh: &BsVehicle, net: &Network, at: IntersectionId) -> bool {
    match veh.reported {
        Position::At(m) if m == at => true,
        Position::On { link, .. } if net.link(link).to == at => true,
        _ => veh.next_hop == Some(at),
    }
}

impl CellHandle {
    /// The next hop for `id` standing at the intersection named `at`. Room to record it is
    /// taken if there is some, never waited for: a decision without room is answered and its
    /// row counted lost; an arrival without room is refused (UNAVAILABLE, nothing changed).
    /// Under `--durability commit` an arrival is answered once its row has committed. The
    /// decision is timed into `agdrp_next_hop_duration_seconds` (refusals included) and the
    /// decision's `latency_us`.
    pub async fn next_hop(&self, id: &str, at: &str, caller: &Caller) -> Result<Hop, CellError> {
        self.credentialed("NextHop", caller)?;
        let mut room = self.room_if_any();
        let begun = Instant::now();
        let r = self.next_hop_in(&mut room, id, at, caller, begun).await;
        self.metrics()
            .next_hop_duration
            .observe(begun.elapsed().as_secs_f64());
        let hop = r?;
        // Only an arrival asked for an acknowledgement (a decision's row is never waited for).
        self.committed(&mut room).await?;
        Ok(hop)
    }

    async fn next_hop_in(
        &self,
        room: &mut Room,
        id: &str,
        at: &str,
        caller: &Caller,
        begun: Instant,
    ) -> Result<Hop, CellError> {
        let net = self.network();
        let at = convert::intersection(net, "at", at)?;
        let (index, destination, session, vehicle) = {
            let mut e = self
                .0
                .vehicles
                .get_mut(id)
                .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
            self.authorize("NextHop", &e, caller)?;
            // Its own authenticated call: it is alive, whatever the answer.
            e.last_heard = Instant::now();
            (e.index, e.destination, e.session.clone(), e.id.clone())
        };
        let learned = self.learned();
        // 1. Under the cell lock: check, and encode the decision for a learned policy.
        let (features, came) = {
            let mut guard = self.cell()?;
            let c = &mut *guard;
            let veh = c.bs.vehicle(index);
            if !veh.active {
                return Err(CellError::NotFound(id.to_owned()));
            }
            if !plausibly_at(veh, net, at) {
                return Err(CellError::FailedPrecondition(format!(
                    "vehicle {id:?} is not at intersection {:?}: the BS last placed it {}",
                    net.intersection(at).name,
                    describe(net, veh.reported)
                )));
            }
            if at == destination {
                let policy = learned
                    .as_ref()
                    .map_or_else(|| c.router.name().to_owned(), |w| w.info.name.clone());
                let slot = c.bs.slot();
                drop(guard);
                if !room.is_reserved() && self.is_persisted() {
                    return Err(self.deny(
                        "NextHop",
                        super::events::Denial::StoreBehind,
                        "the database is behind: the arrival's record has no room yet; retry shortly"
                            .into(),
                    ));
                }
                self.commit_ack(room);
                let trip_travel_time_s = self.arrive(room, id, index)?;
                return Ok(Hop {
                    arrived: true,
                    next: None,
                    link_travel_time_s: 0.0,
                    remaining_travel_time_s: 0.0,
                    uncertainty_s: 0.0,
                    policy,
                    fallback: None,
                    slot,
                    trip_travel_time_s,
                });
            }
            // The link it arrived by: its turns.
            let came = veh.came_into(net, at);
            // Before the first slot: estimate now.
            c.ensure_estimates(net);
            let features = learned.as_ref().map(|w| {
                let mut x = vec![0f32; w.obs_dim()];
                let obs = Observation {
                    network: net,
                    bs: &c.bs,
                    rbs: self.0.rbs,
                    decisions: &[],
                    truth: None,
                    estimates: Some(&c.estimates),
                };
                match w.encoding() {
                    EncodingKind::PerLink => {
                        let mut slots = Vec::new();
                        c.encoder
                            .per_link(&obs, index, Some(at), w.layout(), &mut slots, &mut x);
                    }
                    _ => c.encoder.per_vehicle(&obs, index, Some(at), &mut x),
                }
                // What the pick needs of this slot's estimates (a residual base's costs).
                let prepared =
                    c.decoder
                        .prepare(net, w.route_decoding(), at, came, destination, w.layout());
                (x, prepared)
            });
            (features, came)
        };
        // 2. Off the lock: the learned policy's choice, if there is one.
        let mut fallback = None;
        let mut chosen = None;
        if let (Some(w), Some((x, prepared))) = (&learned, features) {
            match w.infer(x).await {
                Ok(y) => match prepared.pick(net, &y[..w.layout().width()], w.route_guard()) {
                    Some(next) => chosen = Some((next, w.info.name.clone())),
                    None => fallback = Some(Fallback::Error),
                },
                Err(why) => fallback = Some(why),
            }
        }
        // 3. Under the entry and the lock again (in that order): the router if needed, then
        //    record the hop.
        let mut entry = self
            .0
            .vehicles
            .get_mut(id)
            .filter(|e| e.session == session)
            .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        let mut guard = self.cell()?;
        let c = &mut *guard;
        if !c.bs.vehicle(index).active {
            return Err(CellError::NotFound(id.to_owned()));
        }
        let (next, policy) = match chosen {
            Some(x) => x,
            None => {
                let policy = c.router.name();
                let decision = [Decision {
                    vehicle: index,
                    at,
                    destination,
                    came,
                }];
                let obs = Observation {
                    network: net,
                    bs: &c.bs,
                    rbs: self.0.rbs,
                    decisions: &decision,
                    truth: None,
                    estimates: Some(&c.estimates),
                };
                c.hops.clear();
                c.router
                    .route(&obs, &mut c.hops)
                    .map_err(|e| CellError::Internal(e.to_string()))?;
                let next = c
                    .hops
                    .iter()
                    .find(|h| h.vehicle == index)
                    .map(|h| h.next)
                    .ok_or_else(|| {
                        CellError::Internal(format!("router {policy} gave no next hop"))
                    })?;
                (next, policy.to_owned())
            }
        };
        let link = net.link_between(at, next).ok_or_else(|| {
            CellError::Internal(format!("policy {policy} chose a non-adjacent intersection"))
        })?;
        let est = c.estimates[link.index()];
        let remaining = c.cost_to_go(net, next, Some(link), destination);
        if let Some(c) = came.filter(|&c| !net.turn_allowed(c, link)) {
            return Err(CellError::Internal(format!(
                "policy {policy} chose the banned turn {} -> {}",
                net.link_name(c),
                net.link_name(link)
            )));
        }
        c.bs.set_next_hop(net, index, came, link);
        let slot = c.bs.slot();
        entry.hops += 1;
        // Onto another cell's road: that cell is to serve it from now on (`handover`).
        let handover = self.handover_for(link);
        if let Some((to, addr)) = &handover {
            entry.handing = Some((*to, addr.clone()));
        }
        let decided = HopDecided {
            session,
            vehicle,
            slot,
            at,
            link,
            estimated_link_s: est.travel_time_s,
            uncertainty_s: est.travel_time_std_s,
            estimated_remaining_s: remaining,
            policy: policy.clone(),
            fallback,
            latency_us: begun.elapsed().as_micros() as u64,
            at_ms: crate::api::now_ms(),
        };
        self.emit(room, CellEvent::HopDecided(decided));
        drop(guard);
        let session = entry.session.clone();
        drop(entry);
        if let Some((to, addr)) = handover {
            tokio::spawn(self.clone().hand_over(id.into(), session, to, addr));
        }
        Ok(Hop {
            arrived: false,
            next: Some((next, link)),
            link_travel_time_s: est.travel_time_s,
            remaining_travel_time_s: remaining,
            uncertainty_s: est.travel_time_std_s,
            policy,
            fallback,
            slot,
            trip_travel_time_s: None,
        })
    }
}
