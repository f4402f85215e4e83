//! Reports: a vehicle tells the BS where it is, on an RB granted to it.
//!
//! A report is accepted only on an RB granted to that vehicle for a recent slot (each grant
//! once), with a sequence number above the last accepted one and a vehicle timestamp within the
//! configured window; only then does `BsView::report` reset its AoI and the cell tell
//! `ReportAccepted` (a report at the destination also ends the trip). A refusal changes
//! nothing and is told as `ReportRefused` with its reason.

use super::events::{CellEvent, Room};
use super::CellHandle;
use crate::api::convert;
use crate::model::{Position, VehicleId};
use crate::server::config::CellError;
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

    /// Checks and applies a report from `id` (waits for room to record the trip's end first,
    /// in case the report places the vehicle at its destination).
    pub async fn report(&self, id: &str, r: &Report) -> Result<Accepted, CellError> {
        let mut room = self.reserve().await;
        self.report_in(&mut room, id, r)
    }

    /// [`CellHandle::report`] with the room already reserved: synchronous, so no
    /// lock it takes can be held across an `.await`.
    fn report_in(&self, room: &mut Room, id: &str, r: &Report) -> Result<Accepted, CellError> {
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
                    return Err(self.refuse(
                        &e.id,
                        RefusalReason::StaleSeq,
                        format!(
                            "sequence number {} is not above the last accepted one ({last})",
                            r.seq
                        ),
                    ));
                }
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
                return Err(self.refuse(
                    &e.id,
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
            let aoi = c.bs.aoi(e.index);
            let accepted = CellEvent::ReportAccepted {
                vehicle: e.id.clone(),
                index: e.index,
                slot: current,
            };
            self.emit(room, accepted);
            drop(c);
            e.last_seq = Some(r.seq);
            e.last_heard = Instant::now();
            (e.index, e.destination, aoi)
        };
        let arrived = r.position == Position::At(destination);
        let trip_travel_time_s = if arrived {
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
