//! Roads the BS believes slowed: what it can say of incidents from its own estimates
//! (issue #27 §5).
//!
//! The BS is never told of an incident; it sees one when its estimate of a road says so. A
//! road is *slowed* from the slot in which T̂ of one of its links reaches [`SLOW_FACTOR`] ×
//! free flow (the simulator's detection rule, `sim::incidents::DETECT_FACTOR`) until both
//! links have stayed under [`CLEAR_FACTOR`] × free flow for `clear_after` slots (the server:
//! [`CLEAR_AFTER_S`]) — the gap between the two factors and the hold keep an estimate hovering
//! near the threshold, or a noisy one dipping for a slot, from flapping. [`RoadWatch::update`] runs
//! once per slot over the slot's estimates and names each road that changed, so the server
//! tells them once, as events, and keeps no second copy of the estimates.

use super::ids::{LinkId, RoadId};
use super::network::Network;
use super::traffic::LinkEstimate;

/// T̂ / free flow at which a road counts as slowed.
pub const SLOW_FACTOR: f64 = 2.0;
/// T̂ / free flow under which (on both links) a slowed road counts as clear again …
pub const CLEAR_FACTOR: f64 = 1.5;
/// … once it has stayed there this long (seconds).
pub const CLEAR_AFTER_S: f64 = 5.0;

/// A road that changed in this slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RoadChange {
    /// Its estimate reached [`SLOW_FACTOR`]: `factor` is the larger T̂ / free flow of its links.
    Slowed {
        road: RoadId,
        slot: u64,
        factor: f64,
    },
    /// Both links stayed under [`CLEAR_FACTOR`] for the hold; it had been slowed since
    /// `since` (`slot` is the first slot of the hold).
    Cleared { road: RoadId, since: u64, slot: u64 },
}

/// Which roads are slowed now, and since which slot.
#[derive(Clone, Debug, Default)]
pub struct RoadWatch {
    since: Vec<Option<u64>>,
    /// Per slowed road: the first slot of its current run under the clear factor.
    under: Vec<Option<u64>>,
    clear_after: u64,
    count: usize,
}

/// The larger T̂ / free flow of a road's two links.
pub fn road_factor(net: &Network, estimates: &[LinkEstimate], r: RoadId) -> f64 {
    net.road_links(r)
        .iter()
        .copied()
        .map(|l: LinkId| estimates[l.index()].travel_time_s / net.link(l).free_flow_s)
        .fold(0.0, f64::max)
}

impl RoadWatch {
    /// No road slowed, over `net`'s roads; a slowed road clears after `clear_after` slots
    /// under the clear factor (0: at once).
    pub fn new(net: &Network, clear_after: u64) -> Self {
        RoadWatch {
            since: vec![None; net.num_roads()],
            under: vec![None; net.num_roads()],
            clear_after,
            count: 0,
        }
    }

    /// Takes slot `slot`'s estimates (indexed by link); appends each road that changed.
    pub fn update(
        &mut self,
        net: &Network,
        estimates: &[LinkEstimate],
        slot: u64,
        out: &mut Vec<RoadChange>,
    ) {
        if estimates.len() < net.num_links() {
            return;
        }
        for (i, since) in self.since.iter_mut().enumerate() {
            let road = RoadId::from_index(i);
            let factor = road_factor(net, estimates, road);
            let under = &mut self.under[i];
            match *since {
                None if factor >= SLOW_FACTOR => {
                    *since = Some(slot);
                    *under = None;
                    self.count += 1;
                    out.push(RoadChange::Slowed { road, slot, factor });
                }
                Some(from) if factor < CLEAR_FACTOR => {
                    let first = *under.get_or_insert(slot);
                    if slot - first >= self.clear_after {
                        *since = None;
                        *under = None;
                        self.count -= 1;
                        out.push(RoadChange::Cleared {
                            road,
                            since: from,
                            slot: first,
                        });
                    }
                }
                Some(_) => *under = None,
                None => {}
            }
        }
    }

    /// The slot since which `road` has been slowed, if it is.
    pub fn slowed_since(&self, road: RoadId) -> Option<u64> {
        self.since.get(road.index()).copied().flatten()
    }

    /// The roads slowed now, with the slot each has been since, in road order.
    pub fn slowed(&self) -> impl Iterator<Item = (RoadId, u64)> + '_ {
        self.since
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.map(|s| (RoadId::from_index(i), s)))
    }

    /// How many roads are slowed now.
    pub fn count(&self) -> usize {
        self.count
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::GridSpec;

    fn net() -> Network {
        Network::grid(GridSpec {
            rows: 2,
            cols: 2,
            block_x_m: 100.0,
            block_y_m: 100.0,
            free_flow_mps: 10.0,
            capacity: 4.0,
        })
        .unwrap()
    }

    fn estimates(net: &Network, slow: &[(usize, f64)]) -> Vec<LinkEstimate> {
        (0..net.num_links())
            .map(|i| {
                let ft = net.link(LinkId::from_index(i)).free_flow_s;
                let f = slow.iter().find(|s| s.0 == i).map_or(1.0, |s| s.1);
                LinkEstimate {
                    travel_time_s: ft * f,
                    ..LinkEstimate::default()
                }
            })
            .collect()
    }

    #[test]
    fn a_road_is_slowed_at_twice_free_flow_and_clear_only_under_one_and_a_half() {
        let n = net();
        let mut w = RoadWatch::new(&n, 0);
        let mut out = Vec::new();
        w.update(&n, &estimates(&n, &[(3, 1.9)]), 0, &mut out);
        assert!(out.is_empty());
        w.update(&n, &estimates(&n, &[(3, 2.5)]), 1, &mut out);
        let road = n.road_of(LinkId(3));
        assert_eq!(
            out,
            vec![RoadChange::Slowed {
                road,
                slot: 1,
                factor: 2.5
            }]
        );
        assert_eq!((w.count(), w.slowed_since(road)), (1, Some(1)));
        out.clear();
        // Hovering between the two thresholds changes nothing.
        w.update(&n, &estimates(&n, &[(3, 1.7)]), 2, &mut out);
        w.update(&n, &estimates(&n, &[(3, 2.2)]), 3, &mut out);
        assert!(out.is_empty());
        w.update(&n, &estimates(&n, &[(3, 1.2)]), 4, &mut out);
        assert_eq!(
            out,
            vec![RoadChange::Cleared {
                road,
                since: 1,
                slot: 4
            }]
        );
        assert_eq!(w.count(), 0);
        assert_eq!(w.slowed().count(), 0);
    }

    #[test]
    fn either_link_of_a_road_slows_it() {
        let n = net();
        let mut w = RoadWatch::new(&n, 0);
        let mut out = Vec::new();
        w.update(&n, &estimates(&n, &[(0, 3.0), (5, 4.0)]), 7, &mut out);
        let roads: Vec<_> = w.slowed().collect();
        assert_eq!(roads, vec![(RoadId(0), 7), (RoadId(2), 7)]);
    }

    #[test]
    fn a_slowed_road_clears_only_after_the_hold_and_a_dip_restarts_it() {
        let n = net();
        let mut w = RoadWatch::new(&n, 3);
        let mut out = Vec::new();
        w.update(&n, &estimates(&n, &[(3, 3.0)]), 0, &mut out);
        out.clear();
        let clear = estimates(&n, &[]);
        w.update(&n, &clear, 1, &mut out);
        w.update(&n, &clear, 2, &mut out);
        // Slow again before the hold ends: the run under the factor starts over.
        w.update(&n, &estimates(&n, &[(3, 1.8)]), 3, &mut out);
        for t in 4..7 {
            w.update(&n, &clear, t, &mut out);
        }
        assert!(out.is_empty(), "{out:?}");
        w.update(&n, &clear, 7, &mut out);
        let road = n.road_of(LinkId(3));
        assert_eq!(
            out,
            vec![RoadChange::Cleared {
                road,
                since: 0,
                slot: 4
            }]
        );
    }
}
