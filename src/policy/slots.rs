//! The candidate out-links a learned policy scores at one decision, in the order its scores
//! come (issue #26 §1: an action that fits any junction).
//!
//! Paper §III-A scores the four compass directions out of an intersection. That fits a grid;
//! a real city has one-way streets, five-way junctions and two roads leaving the same way. A
//! decision's *slots* are the out-links it may take, each paired with one score of the actor:
//!
//! - [`SlotLayout::Compass`] — four slots, N, E, S, W (the `per-vehicle` encoding's, and the
//!   `per-link` encoding's on a network with a compass table, so that a policy trained on a
//!   grid sees there exactly what it saw in training); a slot is empty where there is no link
//!   that way or the turn onto it is banned;
//! - [`SlotLayout::Links`] — the out-links a vehicle that came by `came` may take, in
//!   [`Network::next_links`] order, padded with empty slots to the network's widest junction.
//!
//! A `per-link` actor scores every slot with one shared head, so its file acts under either
//! layout and on any network (`agent::torch::nets`, docs/POLICY_FORMAT.md). Pure: no I/O.

use crate::model::{Direction, IntersectionId, LinkId, Network};

/// How a decision's candidate out-links map to the actor's score slots.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SlotLayout {
    /// N, E, S, W: slot `d` is the compass table's link heading `d`.
    #[default]
    Compass,
    /// The allowed out-links in `next_links` order, then empty slots up to `width`.
    Links {
        /// The most out-links any intersection of the network has.
        width: usize,
    },
}

impl SlotLayout {
    /// The layout a `per-link` policy uses on `net`: the compass one where the network has a
    /// compass table (every grid), else one slot per out-link of its widest junction.
    pub fn for_network(net: &Network) -> SlotLayout {
        if net.compass().is_ok() {
            SlotLayout::Compass
        } else {
            SlotLayout::Links {
                width: max_out_degree(net),
            }
        }
    }

    /// How many score slots a decision has.
    pub fn width(self) -> usize {
        match self {
            SlotLayout::Compass => Direction::ALL.len(),
            SlotLayout::Links { width } => width,
        }
    }

    /// Fills `out` (cleared first; length [`SlotLayout::width`]) with the slots of a decision
    /// at `at` for a vehicle that came by `came` (`None`: it stands there and may take any
    /// out-link).
    pub fn fill(
        self,
        net: &Network,
        at: IntersectionId,
        came: Option<LinkId>,
        out: &mut Vec<Option<LinkId>>,
    ) {
        out.clear();
        match self {
            SlotLayout::Compass => {
                out.extend(Direction::ALL.map(|d| net.outgoing_allowed(at, d, came)));
            }
            SlotLayout::Links { width } => {
                let links = net.next_links(at, came);
                assert!(
                    links.len() <= width,
                    "intersection {} has {} out-links, the layout {width}",
                    net.intersection(at).name,
                    links.len()
                );
                out.extend(links.iter().map(|&l| Some(l)));
                out.resize(width, None);
            }
        }
    }

    /// [`SlotLayout::fill`] into a new vector.
    pub fn slots(
        self,
        net: &Network,
        at: IntersectionId,
        came: Option<LinkId>,
    ) -> Vec<Option<LinkId>> {
        let mut v = Vec::with_capacity(self.width());
        self.fill(net, at, came, &mut v);
        v
    }
}

/// The most out-links any intersection of `net` has (at least 1).
pub fn max_out_degree(net: &Network) -> usize {
    (0..net.num_intersections())
        .map(|m| net.outgoing(IntersectionId::from_index(m)).len())
        .max()
        .unwrap_or(1)
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::decode::test_grid::grid;

    #[test]
    fn a_grid_gets_the_compass_layout_with_its_missing_directions_empty() {
        let net = grid();
        assert_eq!(SlotLayout::for_network(&net), SlotLayout::Compass);
        let corner = IntersectionId::from_index(0);
        let s = SlotLayout::Compass.slots(&net, corner, None);
        assert_eq!(s.len(), 4);
        assert_eq!(s.iter().flatten().count(), 2);
        for (d, slot) in Direction::ALL.iter().zip(&s) {
            assert_eq!(*slot, net.outgoing_in(corner, *d));
        }
    }

    #[test]
    fn the_links_layout_lists_the_allowed_out_links_then_pads() {
        let net = grid();
        let at = IntersectionId::from_index(12);
        let layout = SlotLayout::Links { width: 6 };
        let s = layout.slots(&net, at, None);
        assert_eq!(s.len(), 6);
        let listed: Vec<LinkId> = s.iter().flatten().copied().collect();
        assert_eq!(listed, net.outgoing(at));
        assert!(s[4..].iter().all(Option::is_none));
        assert_eq!(max_out_degree(&net), 4);
    }
}
