//! Reports: a vehicle tells the BS where it is, on an RB granted to it.
//!
//! A report is accepted only from the vehicle's own session (its token), on an RB granted to
//! that vehicle for a recent slot (each grant once), with a sequence number above the last
//! accepted one by at most `max_seq_step`, a vehicle timestamp within the configured window
//! (either side), a speed that is finite, non-negative and within the limit, and a position
//! the vehicle can have reached from its last accepted one at that limit (straight-line
//! distance, so a real route is never refused, plus a slack); only then does `BsView::report`
//! reset its AoI and the cell tell `ReportAccepted` (a report at the destination also ends
//! the trip). A refusal changes nothing and is told as `ReportRefused` with its reason.

use super::events::{CellEvent, Room};
use super::CellHandle;
use crate::api::convert;
use crate::model::{Position, VehicleId};
use crate::server::config::CellError;
use crate::server::identity::Caller;
use crate::server::metrics::RefusalReason;
use std::sync::Arc;
use std::time::Instant;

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
    /// The report placed the vehicle at its destination: its trip ended.
    pub arrived: bool,
    /// That trip's realised travel time (s), as the cell measured it.
    pub trip_travel_time_s: Option<f64>,
}

/// A reported point this close to an intersection is at it.
pub const SNAP_AT_INTERSECTION_M: f64 = 5.0;

impl CellHandle {
    /// Tells a refused report and returns the refusal.
    fn refuse(&self, vehicle: &Arc<str>, why: RefusalReason, reason: String) -> CellError {
        let refused = CellEvent::ReportRefused {
            vehicle: vehicle.clone(),
            reason: why,
        };
        self.emit(&mut Room::default(), refused);
        CellError::FailedPrecondition(reason)
    }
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

    /// Checks and applies a report from `id`. Room to record the trip's end is taken first
    /// if there is some, in case the report places the vehicle at its destination; without it
    /// the report is applied and the trip left open (the vehicle's `NextHop` there ends it).
    /// Under `--durability commit` an arrival is answered once its row has committed.
    pub async fn report(
        &self,
        id: &str,
        r: &Report,
        caller: &Caller,
    ) -> Result<Accepted, CellError> {
        self.credentialed("Report", caller)?;
        let mut room = self.room_if_any();
        let a = self.report_in(&mut room, id, r, caller)?;
        // Only an arrival asked for an acknowledgement.
        self.committed(&mut room).await?;
        Ok(a)
    }

    /// The fastest a vehicle may report, or be implied to move (m/s).
    pub fn speed_limit_mps(&self) -> f64 {
        self.0.speed_limit_mps * self.0.cfg.limits.speed_factor
    }

    /// [`CellHandle::report`] with the room already reserved: synchronous, so no
    /// lock it takes can be held across an `.await`.
    fn report_in(
        &self,
        room: &mut Room,
        id: &str,
        r: &Report,
        caller: &Caller,
    ) -> Result<Accepted, CellError> {
        convert::non_negative("speed_mps", r.speed_mps)?;
        let limit = self.speed_limit_mps();
        if r.speed_mps > limit {
            return Err(convert::FieldError::new(
                "speed_mps",
                format!(
                    "{} m/s is above the cell's limit of {limit:.1} m/s",
                    r.speed_mps
                ),
            )
            .into());
        }
        let cfg = self.config();
        let (index, destination, aoi_slots) = {
            let mut e = self
                .0
                .vehicles
                .get_mut(id)
                .ok_or_else(|| CellError::NotFound(id.to_owned()))?;
            self.authorize("Report", &e, caller)?;
            // Its own authenticated call: it is alive, whatever the report's fate.
            e.last_heard = Instant::now();
            let last = e.last_seq.unwrap_or(0);
            if e.last_seq.is_some() && r.seq <= last {
                return Err(self.refuse(
                    &e.id,
                    RefusalReason::StaleSeq,
                    format!(
                        "sequence number {} is not above the last accepted one ({last})",
                        r.seq
                    ),
                ));
            }
            let step = cfg.limits.max_seq_step;
            if r.seq.saturating_sub(last) > step {
                return Err(self.refuse(
                    &e.id,
                    RefusalReason::SeqJump,
                    format!(
                        "sequence number {} is more than {step} above the last accepted one ({last})",
                        r.seq
                    ),
                ));
            }
            let skew = (r.vehicle_time_ms as i128 - crate::api::now_ms() as i128).unsigned_abs();
            let window = cfg.report_window.as_millis();
            if skew > window {
                return Err(self.refuse(
                    &e.id,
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
                return Err(self.refuse(
                    &e.id,
                    RefusalReason::SlotNotStarted,
                    format!("slot {} has not started (current slot {current})", r.slot),
                ));
            }
            if current - r.slot > grace {
                // Late, but for a slot it really held a grant in: it uses its grants, so it is
                // not demoted (under overload a late fleet is not starved).
                let v = e.index.index();
                if c.granted_at[v].held(r.slot) {
                    c.unused[v] = 0;
                }
                return Err(self.refuse(
                    &e.id,
                    RefusalReason::GrantExpired,
                    format!(
                        "the grants of slot {} have expired (current slot {current}, grace {grace})",
                        r.slot
                    ),
                ));
            }
            let (from, since) = e.fix;
            let dt_s = (current.saturating_sub(since) + 1) as f64 * cfg.slot_ms / 1000.0;
            let reach = limit * dt_s + cfg.limits.position_slack_m;
            let net = self.network();
            let (x0, y0) = crate::model::snap::xy(net, from);
            let (x1, y1) = crate::model::snap::xy(net, r.position);
            let moved = (x1 - x0).hypot(y1 - y0);
            if moved > reach {
                return Err(self.refuse(
                    &e.id,
                    RefusalReason::Implausible,
                    format!(
                        "position: {} is {moved:.0} m from where the vehicle was last accepted \
                         {dt_s:.1} s ago; at most {reach:.0} m is reachable",
                        super::describe(net, r.position)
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
                        return Err(self.refuse(
                            &e.id,
                            RefusalReason::GrantUsed,
                            format!("RB {} of slot {} was already reported on", r.rb, r.slot),
                        ));
                    }
                    *used = true;
                }
                _ if r.rb as usize >= rbs => {
                    return Err(self.refuse(
                        &e.id,
                        RefusalReason::NoSuchRb,
                        format!("RB {} does not exist (the cell has {rbs} RBs)", r.rb),
                    ))
                }
                _ => {
                    return Err(self.refuse(
                        &e.id,
                        RefusalReason::NoGrant,
                        format!(
                            "RB {} was not granted to this vehicle in slot {}",
                            r.rb, r.slot
                        ),
                    ))
                }
            }
            c.bs.report(e.index, r.position);
            c.unused[e.index.index()] = 0;
            c.reported[e.index.index()] = true;
            let aoi = c.bs.aoi(e.index);
            let accepted = CellEvent::ReportAccepted {
                vehicle: e.id.clone(),
                index: e.index,
                slot: current,
            };
            self.emit(room, accepted);
            drop(c);
            e.last_seq = Some(r.seq);
            e.fix = (r.position, current);
            e.speed_mps = r.speed_mps;
            (e.index, e.destination, aoi)
        };
        // Without room for the trip's end the trip stays open: `NextHop` at the destination
        // ends it once there is room.
        let arrived =
            r.position == Position::At(destination) && (room.is_reserved() || !self.is_persisted());
        let trip_travel_time_s = if arrived {
            self.commit_ack(room);
            self.arrive(room, id, index)?
        } else {
            None
        };
        Ok(Accepted {
            aoi_slots,
            arrived,
            trip_travel_time_s,
        })
    }

    /// Ends the trip of `id` (still the attachment `index`) at its destination; its realised
    /// travel time, if it was still that attachment.
    pub(super) fn arrive(
        &self,
        room: &mut Room,
        id: &str,
        index: VehicleId,
    ) -> Result<Option<f64>, CellError> {
        let ended = self.end_if(room, id, index, crate::store::TripOutcome::Arrived)?;
        if ended.is_some() {
            tracing::debug!(vehicle = %id, "arrived");
        }
        Ok(ended.and_then(|t| t.travel_time_s))
    }
}
