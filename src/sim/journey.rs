//! A CV's journey as SUMO's `tripinfo` tells one (issue #26 §3): when it entered the cell and
//! left its origin, the links it took, how long it stood waiting for a next hop, and the time
//! it would have taken at its own cruising speed with the roads empty — kept by the
//! environment per CV and handed out at arrival ([`Arrival`]) for [`super::tripinfo`].

use super::trips::TripTable;
use crate::model::{LinkId, VehicleId};

/// A journey's name in FCD and tripinfo: its trip's id when CV `v` drives one of the trip
/// file's, else `cv{i}` for the id's first journey and `cv{i}.{k}` after `k` earlier ones
/// (SUMO's own ids for repeated flows are `flow.k`).
pub fn name(trips: &TripTable, v: VehicleId, trip: Option<u32>, k: u32) -> String {
    match (trip, k) {
        (Some(trip), _) => trips.id(trip).to_owned(),
        (None, 0) => format!("cv{}", v.index()),
        (None, k) => format!("cv{}.{k}", v.index()),
    }
}

/// What the environment keeps of a CV's current journey.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Journey {
    /// The slot it entered the cell (stood at its origin).
    pub born: u64,
    /// The slot it left its origin (its first hop), once it has.
    pub departed: Option<u64>,
    /// The trip of the scenario's trip file it drives, if any.
    pub trip: Option<u32>,
    /// The slot it last came to stand at an intersection (its origin: `born`).
    reached: u64,
    pub first_link: Option<LinkId>,
    pub last_link: Option<LinkId>,
    /// Metres of link entered so far (whole links: it only leaves one at its end).
    pub route_m: f64,
    /// Seconds its links take at `min(cruise, v_ff)` with no congestion.
    pub ideal_s: f64,
    /// Seconds its links take at their free-flow speeds.
    pub free_flow_s: f64,
    /// Slots stood at intersections after the first hop, waiting for the next.
    pub wait_slots: u64,
    /// How many of those stands lasted at least a slot.
    pub waits: u32,
}

impl Journey {
    /// A journey beginning at slot `born`.
    pub fn new(born: u64, trip: Option<u32>) -> Self {
        Journey {
            born,
            trip,
            reached: born,
            ..Journey::default()
        }
    }

    /// It enters `link` (`length_m` long, `free_flow_s` at its speed limit, driven at
    /// `speed_mps` when free) at slot `t`.
    pub fn hop(&mut self, t: u64, link: LinkId, length_m: f64, free_flow_s: f64, speed_mps: f64) {
        if self.first_link.is_some() {
            let stood = t.saturating_sub(self.reached);
            self.wait_slots += stood;
            self.waits += u32::from(stood > 0);
        } else {
            self.first_link = Some(link);
            self.departed = Some(t);
        }
        self.last_link = Some(link);
        self.route_m += length_m;
        self.ideal_s += length_m / speed_mps;
        self.free_flow_s += free_flow_s;
    }

    /// It comes to stand at an intersection, from slot `t` on.
    pub fn stand(&mut self, t: u64) {
        self.reached = t;
    }
}

/// A journey that ended at its destination in the last step.
#[derive(Clone, Debug, PartialEq)]
pub struct Arrival {
    pub vehicle: VehicleId,
    /// Which journey of its id (0 first; ids are reused under continuous demand).
    pub journey_no: u32,
    /// The slot it arrived (stood at its destination).
    pub arrived: u64,
    /// Its speed on the last link when it arrived (m/s).
    pub arrival_speed_mps: f64,
    /// Its cruising speed (m/s).
    pub cruise_mps: f64,
    pub journey: Journey,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_count_only_stands_after_the_first_hop_and_route_length_adds_up() {
        let mut j = Journey::new(3, Some(7));
        j.hop(5, LinkId(0), 200.0, 20.0, 10.0); // two slots at the origin: a departure delay
        j.stand(25);
        j.hop(25, LinkId(2), 100.0, 10.0, 10.0); // on at once: no wait
        j.stand(40);
        j.hop(44, LinkId(4), 50.0, 5.0, 5.0); // four slots waiting
        assert_eq!((j.wait_slots, j.waits), (4, 1));
        assert_eq!(
            (j.first_link, j.last_link),
            (Some(LinkId(0)), Some(LinkId(4)))
        );
        assert_eq!(j.route_m, 350.0);
        assert!((j.ideal_s - 40.0).abs() < 1e-12);
        assert!((j.free_flow_s - 35.0).abs() < 1e-12);
        assert_eq!((j.born, j.trip, j.departed), (3, Some(7), Some(5)));
    }
}
