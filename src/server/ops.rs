//! Reports and next hops on the live cell.
//!
//! A report is accepted only on an RB granted to that vehicle for a recent slot (each grant
//! once), with a sequence number above the last accepted one and a vehicle timestamp within the
//! configured window; only then does `BsView::report` reset its AoI. A refusal changes nothing.
//! A next hop is asked by a vehicle standing at an intersection the BS can believe it is at
//! (its last report, the end of the link it reported on, or the next hop it was given) and
//! answered by the learned policy when one is loaded ([`super::policy`], its direction scores
//! decoded as in the simulator: masked argmax or the residual pick on T̂; the analytic router
//! stands in when it cannot answer in time) or by the analytic router on a one-decision
//! [`Observation`], with the BS's estimate of the chosen link (this slot's estimates) and the
//! T̂ shortest-path cost of the rest of the route.

use super::config::CellError;
use super::metrics::RefusalReason;
use super::policy::Fallback;
use super::state::{describe, CellHandle};
use crate::api::convert;
use crate::model::{IntersectionId, LinkId, Position, VehicleId};
use crate::policy::encoding::PER_VEHICLE_OBS_DIM;
use crate::policy::{Decision, Observation};
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// A validated report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Report {
    pub position: Position,
    pub speed_mps: f64,
    pub vehicle_time_ms: i64,
    pub slot: u64,
    pub rb: u32,
    pub seq: u64,
}

/// An accepted report's effect.
#[derive(Clone, Debug, PartialEq)]
pub struct Accepted {
    pub aoi_slots: u64,
    pub arrived: bool,
    /// The end of the trip, when the report placed the vehicle at its destination.
    pub trip: Option<crate::store::TripEnd>,
}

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
    /// The vehicle's session (the decision's key in the database).
    pub session: String,
    /// The slot it was decided in.
    pub slot: u64,
    /// The end of the trip, when `at` was the destination.
    pub trip: Option<crate::store::TripEnd>,
}

/// A reported point this close to an intersection is at it.
pub const SNAP_AT_INTERSECTION_M: f64 = 5.0;

fn refuse(counted: &CellHandle, why: RefusalReason, reason: String) -> CellError {
    counted.counters().reports_refused.fetch_add(1, Relaxed);
    counted.metrics().refused(why);
    CellError::FailedPrecondition(reason)
}

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

impl CellHandle {
    /// Matches a reported point of `id` to the road network (`crate::model::snap`): at an
    /// intersection within 5 m, else on the nearest link within the snap tolerance, in the
    /// direction the vehicle was last placed on or sent along.
    pub fn snap_point(&self, id: &str, x: f64, y: f64) -> Result<Position, CellError> {
        use crate::model::snap::{choose, snap, Snap};
        let index = self
            .0
            .vehicles
            .get(id)
            .map(|e| e.index)
            .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
        let net = self.network();
        let tol = self.config().snap_tolerance_m;
        match snap(net, x, y, tol, SNAP_AT_INTERSECTION_M) {
            Snap::At(m) => Ok(Position::At(m)),
            Snap::On(cands) => {
                let (last, next) = {
                    let c = self.cell()?;
                    let v = c.bs.vehicle(index);
                    (v.reported, v.next_hop)
                };
                let c = choose(net, &cands, last, next);
                Ok(Position::On {
                    link: c.link,
                    offset_m: c.offset_m,
                })
            }
            Snap::Off { nearest_m } => Err(convert::FieldError::new(
                "position.coordinates",
                format!(
                    "({x}, {y}) is off the road network: {nearest_m:.1} m from the nearest road (tolerance {tol} m)"
                ),
            )
            .into()),
        }
    }

    /// Checks and applies a report from `id`.
    pub fn report(&self, id: &str, r: &Report) -> Result<Accepted, CellError> {
        convert::non_negative("speed_mps", r.speed_mps)?;
        let cfg = self.config();
        let (index, destination, aoi_slots) = {
            let mut e = self
                .0
                .vehicles
                .get_mut(id)
                .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
            if let Some(last) = e.last_seq {
                if r.seq <= last {
                    return Err(refuse(
                        self,
                        RefusalReason::StaleSeq,
                        format!(
                            "sequence number {} is not above the last accepted one ({last})",
                            r.seq
                        ),
                    ));
                }
            }
            let skew = (r.vehicle_time_ms as i128 - now_ms() as i128).unsigned_abs();
            let window = cfg.report_window.as_millis();
            if skew > window {
                return Err(refuse(
                    self,
                    RefusalReason::TimestampWindow,
                    format!(
                        "vehicle_time_ms {} is {skew} ms from the server clock (window ±{window} ms)",
                        r.vehicle_time_ms
                    ),
                ));
            }
            let mut c = self.cell()?;
            let current = c.bs.slot();
            if !c.bs.vehicle(e.index).active {
                return Err(CellError::NotFound(id.to_owned()));
            }
            let grace = cfg.grant_grace_slots;
            if r.slot > current || !c.started {
                return Err(refuse(
                    self,
                    RefusalReason::SlotNotStarted,
                    format!("slot {} has not started (current slot {current})", r.slot),
                ));
            }
            if current - r.slot > grace {
                return Err(refuse(
                    self,
                    RefusalReason::GrantExpired,
                    format!(
                        "the grants of slot {} have expired (current slot {current}, grace {grace})",
                        r.slot
                    ),
                ));
            }
            let rbs = self.0.rbs;
            let cell = c
                .recent
                .iter_mut()
                .find(|(s, _)| *s == r.slot)
                .and_then(|(_, row)| row.get_mut(r.rb as usize));
            match cell {
                Some((Some(holder), used)) if *holder == e.index => {
                    if *used {
                        return Err(refuse(
                            self,
                            RefusalReason::GrantUsed,
                            format!("RB {} of slot {} was already reported on", r.rb, r.slot),
                        ));
                    }
                    *used = true;
                }
                _ if r.rb as usize >= rbs => {
                    return Err(refuse(
                        self,
                        RefusalReason::NoSuchRb,
                        format!("RB {} does not exist (the cell has {rbs} RBs)", r.rb),
                    ))
                }
                _ => {
                    return Err(refuse(
                        self,
                        RefusalReason::NoGrant,
                        format!(
                            "RB {} was not granted to this vehicle in slot {}",
                            r.rb, r.slot
                        ),
                    ))
                }
            }
            c.bs.report(e.index, r.position);
            let aoi = c.bs.aoi(e.index);
            drop(c);
            e.last_seq = Some(r.seq);
            e.last_heard = Instant::now();
            (e.index, e.destination, aoi)
        };
        self.counters().reports_accepted.fetch_add(1, Relaxed);
        self.metrics().reports_accepted.inc();
        let arrived = r.position == Position::At(destination);
        let trip = if arrived {
            self.arrive(id, index)?
        } else {
            None
        };
        Ok(Accepted {
            aoi_slots,
            arrived,
            trip,
        })
    }

    fn arrive(
        &self,
        id: &str,
        index: VehicleId,
    ) -> Result<Option<crate::store::TripEnd>, CellError> {
        let trip = self.detach_if(id, index, crate::store::TripOutcome::Arrived)?;
        self.counters().arrived.fetch_add(1, Relaxed);
        tracing::debug!(vehicle = %id, "arrived");
        Ok(trip)
    }

    /// The next hop for `id` standing at the intersection named `at` (timed into
    /// `agdrp_next_hop_duration_seconds`, refusals included).
    pub async fn next_hop(&self, id: &str, at: &str) -> Result<Hop, CellError> {
        let begun = Instant::now();
        let r = self.next_hop_untimed(id, at).await;
        self.metrics()
            .next_hop_duration
            .observe(begun.elapsed().as_secs_f64());
        r
    }

    /// Where the BS can believe `v` stands at an intersection `at`: it last reported there, or
    /// on a link that ends there, or the BS last told it to drive there (it need not report
    /// on the way: a CV reports only on its grants).
    fn plausibly_at(
        veh: &crate::model::BsVehicle,
        net: &crate::model::Network,
        at: IntersectionId,
    ) -> bool {
        match veh.reported {
            Position::At(m) if m == at => true,
            Position::On { link, .. } if net.link(link).to == at => true,
            _ => veh.next_hop == Some(at),
        }
    }

    async fn next_hop_untimed(&self, id: &str, at: &str) -> Result<Hop, CellError> {
        let net = self.network();
        let at = convert::intersection(net, "at", at)?;
        let (index, destination, session) = {
            let mut e = self
                .0
                .vehicles
                .get_mut(id)
                .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
            e.last_heard = Instant::now();
            (e.index, e.destination, e.session.clone())
        };
        let learned = self.learned();
        // 1. Under the cell lock: check, and encode the decision for a learned policy.
        let features = {
            let mut guard = self.cell()?;
            let c = &mut *guard;
            let veh = c.bs.vehicle(index);
            if !veh.active {
                return Err(CellError::NotFound(id.to_owned()));
            }
            if !Self::plausibly_at(veh, net, at) {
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
                let trip = self.arrive(id, index)?;
                return Ok(Hop {
                    arrived: true,
                    next: None,
                    link_travel_time_s: 0.0,
                    remaining_travel_time_s: 0.0,
                    uncertainty_s: 0.0,
                    policy,
                    fallback: None,
                    session,
                    slot,
                    trip,
                });
            }
            if c.estimates.len() != net.num_links() {
                // Before the first slot: estimate now.
                c.refresh_estimates(net);
            }
            learned.as_ref().map(|w| {
                let mut x = [0f32; PER_VEHICLE_OBS_DIM];
                let obs = Observation {
                    network: net,
                    bs: &c.bs,
                    rbs: self.0.rbs,
                    decisions: &[],
                    truth: None,
                    estimates: Some(&c.estimates),
                };
                c.encoder.per_vehicle(&obs, index, Some(at), &mut x);
                // What the pick needs of this slot's estimates (a residual base's costs).
                let prepared = c.decoder.prepare(net, w.route_decoding(), at, destination);
                (x, prepared)
            })
        };
        // 2. Off the lock: the learned policy's choice, if there is one.
        let mut fallback = None;
        let mut chosen = None;
        if let (Some(w), Some((x, prepared))) = (&learned, features) {
            match w.infer(x).await {
                Ok(y) => match prepared.pick(net, &y[..4], w.route_guard()) {
                    Some(next) => chosen = Some((next, w.info.name.clone())),
                    None => fallback = Some(Fallback::Error),
                },
                Err(why) => fallback = Some(why),
            }
        }
        // 3. Under the lock again: the router if needed, then record the hop.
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
        let remaining = c.decoder.travel_time_to_go(net, next, destination);
        c.bs.set_next_hop(index, next);
        let slot = c.bs.slot();
        drop(guard);
        if let Some(mut e) = self.0.vehicles.get_mut(id) {
            e.hops += 1;
        }
        self.counters().next_hops.fetch_add(1, Relaxed);
        let m = self.metrics();
        m.decisions.with_label_values(&[policy.as_str()]).inc();
        if let Some(why) = fallback {
            m.policy_fallbacks.with_label_values(&[why.label()]).inc();
        }
        Ok(Hop {
            arrived: false,
            next: Some((next, link)),
            link_travel_time_s: est.travel_time_s,
            remaining_travel_time_s: remaining,
            uncertainty_s: est.travel_time_std_s,
            policy,
            fallback,
            session,
            slot,
            trip: None,
        })
    }
}
