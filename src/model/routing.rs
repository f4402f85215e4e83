//! Shortest paths on the road graph for the analytic routers.
//!
//! Routers re-plan at every intersection, so what they need is "the cost to the destination from
//! every intersection" for a given link-cost vector: one reverse Dijkstra from the destination
//! over the links into each intersection. The next hop is then the out-link minimising
//! `cost(l) + rest(l)`, ties broken in [`Network::outgoing`]'s order (N, E, S, W, then heading)
//! so decisions are deterministic. Buffers are reused across calls.
//!
//! On a network with banned turns (`network::turns`) the cost to go depends on the link a
//! vehicle arrives by, so the reverse Dijkstra runs over links: `rest(l)` is the cost from the
//! end of `l` on, by allowed turns, and the candidates are the links the vehicle's turn allows
//! ([`Network::next_links`]). The cost from an intersection is then that of a vehicle standing
//! there (any out-link): what features, potentials and cost-to-go answers read. Without banned
//! turns both are the plain intersection Dijkstra, so every earlier figure is unchanged.
//!
//! A [`TurnPenalty`] (the routers' `policy.turn_penalty_s`, off by default) adds seconds for
//! every turn a route makes, counted by heading change as `scripts/sumo_turns.py` counts them
//! (over 30°: one turn; over 150°: a U-turn, two). Free-flow times price no turn, so among
//! equally long paths — every monotone path across a grid — the tie-break alone picks how often
//! a route turns, and SUMO slows for every turn (docs/RESULTS.md, "The bridge's own cost,
//! separated"). With a penalty the reverse Dijkstra runs over links (a turn is a pair of
//! links), banned turns or not.

use super::ids::{IntersectionId, LinkId};
use super::network::Network;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Entry(f64, u32);
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Seconds added to a route for each turn it makes (module docs); 0: off.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TurnPenalty(pub f64);

impl TurnPenalty {
    /// Whether it adds nothing (then routing is exactly as without it).
    #[inline]
    pub fn is_off(self) -> bool {
        self.0 == 0.0
    }

    /// What leaving by `next` costs a vehicle that arrived by `came` (`None`: standing there,
    /// no turn).
    #[inline]
    pub fn of(self, net: &Network, came: Option<LinkId>, next: LinkId) -> f64 {
        match came {
            Some(c) if !self.is_off() => self.0 * f64::from(turns_between(net, c, next)),
            _ => 0.0,
        }
    }
}

/// The turns from link `a` onto link `b` by heading change: 0 up to 30°, 1 up to 150°, 2 past
/// it (a U-turn), as `scripts/sumo_turns.py` counts a SUMO route's.
pub fn turns_between(net: &Network, a: LinkId, b: LinkId) -> u32 {
    let d = (net.link(b).heading_deg - net.link(a).heading_deg).rem_euclid(360.0);
    let change = d.min(360.0 - d);
    if change > 150.0 {
        2
    } else if change > 30.0 {
        1
    } else {
        0
    }
}

/// The costs to one destination: from every intersection (a vehicle standing there) and, on a
/// network with banned turns, from the end of every link.
#[derive(Clone, Copy, Debug)]
pub struct ToDest<'a> {
    /// Per intersection.
    pub node: &'a [f64],
    /// Per link, the cost from its end on; empty without banned turns (then `node[to(l)]`).
    link: &'a [f64],
    /// The turn penalty the costs were computed with (added by [`best_next_link`]).
    penalty: TurnPenalty,
}

impl ToDest<'_> {
    /// The cost to the destination from the end of `l`, arriving by `l`.
    #[inline]
    pub fn rest_after(&self, net: &Network, l: LinkId) -> f64 {
        if self.link.is_empty() {
            self.node[net.link(l).to.index()]
        } else {
            self.link[l.index()]
        }
    }
    /// The cost to the destination of a vehicle at `at` that arrived by `came` (its turns
    /// bind), or stands there (`None`).
    #[inline]
    pub fn from(&self, net: &Network, at: IntersectionId, came: Option<LinkId>) -> f64 {
        came.map_or(self.node[at.index()], |l| self.rest_after(net, l))
    }
    /// The cost to the destination of leaving by `l`: `cost[l]` and the rest after it.
    #[inline]
    pub fn via(&self, net: &Network, cost: &[f64], l: LinkId) -> f64 {
        cost[l.index()] + self.rest_after(net, l)
    }
}

/// Reusable Dijkstra state.
#[derive(Clone, Debug, Default)]
pub struct Dijkstra {
    heap: BinaryHeap<Entry>,
    dist: Vec<f64>,
    link_dist: Vec<f64>,
    penalty: TurnPenalty,
}

impl Dijkstra {
    /// Routes that pay `penalty` for each turn (`Default`: none).
    pub fn with_penalty(penalty: TurnPenalty) -> Self {
        Dijkstra {
            penalty,
            ..Dijkstra::default()
        }
    }

    /// Fills and returns the cost from every intersection to `dest` under `cost[link]`
    /// (non-negative). Unreachable intersections get `f64::INFINITY`.
    pub fn costs_to(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) -> &[f64] {
        self.to_dest(net, dest, cost).node
    }

    /// The costs to `dest` from every intersection and (banned turns) from every link's end.
    pub fn to_dest(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) -> ToDest<'_> {
        debug_assert_eq!(cost.len(), net.num_links());
        if net.has_turn_restrictions() || !self.penalty.is_off() {
            self.by_links(net, dest, cost);
        } else {
            self.link_dist.clear();
            self.by_intersections(net, dest, cost);
        }
        ToDest {
            node: &self.dist,
            link: &self.link_dist,
            penalty: self.penalty,
        }
    }

    fn by_intersections(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) {
        self.dist.clear();
        self.dist.resize(net.num_intersections(), f64::INFINITY);
        self.heap.clear();
        self.dist[dest.index()] = 0.0;
        self.heap.push(Entry(0.0, dest.0));
        while let Some(Entry(d, m)) = self.heap.pop() {
            if d > self.dist[m as usize] {
                continue;
            }
            for &inbound in net.incoming(IntersectionId(m)) {
                let from = net.link(inbound).from;
                let nd = d + cost[inbound.index()];
                if nd < self.dist[from.index()] {
                    self.dist[from.index()] = nd;
                    self.heap.push(Entry(nd, from.0));
                }
            }
        }
    }

    /// `link_dist[l]` = the cheapest cost from the end of `l` to `dest` by allowed turns, each
    /// turn paying the penalty (0 for links into `dest`); `dist[m]` = the best `cost[l] +
    /// link_dist[l]` over `m`'s outgoing links (0 at `dest`; standing, a vehicle turns not).
    fn by_links(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) {
        let penalty = self.penalty;
        let h = &mut self.link_dist;
        h.clear();
        h.resize(net.num_links(), f64::INFINITY);
        self.heap.clear();
        for &l in net.incoming(dest) {
            h[l.index()] = 0.0;
            self.heap.push(Entry(0.0, l.0));
        }
        while let Some(Entry(d, l)) = self.heap.pop() {
            let l = LinkId(l);
            if d > h[l.index()] {
                continue;
            }
            let through = d + cost[l.index()];
            for &before in net.turns_into(l) {
                let c = through + penalty.of(net, Some(before), l);
                if c < h[before.index()] {
                    h[before.index()] = c;
                    self.heap.push(Entry(c, before.0));
                }
            }
        }
        self.dist.clear();
        self.dist.extend((0..net.num_intersections()).map(|m| {
            let m = IntersectionId::from_index(m);
            if m == dest {
                return 0.0;
            }
            net.outgoing(m)
                .iter()
                .map(|&l| cost[l.index()] + h[l.index()])
                .fold(f64::INFINITY, f64::min)
        }));
    }
}

/// Costs-to-destination under one link-cost vector, each destination's computed once and kept
/// until [`DistCache::reset`] (a slot's worth of decisions shares them; buffers are reused).
#[derive(Clone, Debug, Default)]
pub struct DistCache {
    sp: Dijkstra,
    /// (destination, per intersection, per link — empty without banned turns).
    entries: Vec<(IntersectionId, Vec<f64>, Vec<f64>)>,
    used: usize,
}

impl DistCache {
    /// A cache whose routes pay `penalty` for each turn.
    pub fn with_penalty(penalty: TurnPenalty) -> Self {
        DistCache {
            sp: Dijkstra::with_penalty(penalty),
            ..DistCache::default()
        }
    }

    /// Forgets every destination (call when the link costs change).
    pub fn reset(&mut self) {
        self.used = 0;
    }

    /// The cost from every intersection to `dest` under `cost` (the same `cost` since the last
    /// reset).
    pub fn to(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) -> &[f64] {
        self.to_dest(net, dest, cost).node
    }

    /// The costs to `dest` under `cost` (the same `cost` since the last reset), per
    /// intersection and per link.
    pub fn to_dest(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) -> ToDest<'_> {
        let pos = match self.entries[..self.used]
            .iter()
            .position(|(d, _, _)| *d == dest)
        {
            Some(p) => p,
            None => {
                let to = self.sp.to_dest(net, dest, cost);
                if self.used == self.entries.len() {
                    self.entries.push((dest, Vec::new(), Vec::new()));
                }
                let slot = &mut self.entries[self.used];
                slot.0 = dest;
                slot.1.clear();
                slot.1.extend_from_slice(to.node);
                slot.2.clear();
                slot.2.extend_from_slice(to.link);
                self.used += 1;
                self.used - 1
            }
        };
        let (_, node, link) = &self.entries[pos];
        ToDest {
            node,
            link,
            penalty: self.sp.penalty,
        }
    }
}

/// The best link out of `at` for a vehicle that came by `came` (None: standing there) given
/// the link costs and the costs to its destination (the turn onto it paying `to`'s penalty);
/// `None` if it has no way on.
pub fn best_next_link(
    net: &Network,
    at: IntersectionId,
    came: Option<LinkId>,
    cost: &[f64],
    to: ToDest<'_>,
) -> Option<LinkId> {
    let mut best: Option<(f64, LinkId)> = None;
    for &l in net.next_links(at, came) {
        let c = to.via(net, cost, l) + to.penalty.of(net, came, l);
        if best.is_none_or(|(b, _)| c < b) {
            best = Some((c, l));
        }
    }
    best.map(|(_, l)| l)
}

/// All-pairs free-flow time to each destination, `table[dest * M + from]` (static routing data;
/// with banned turns, a vehicle standing at `from`).
pub fn free_flow_table(net: &Network) -> Vec<f64> {
    FreeFlowRoutes::new(net).node
}

/// The free-flow costs to every destination, computed once: the static routing data of
/// `shortest-free-flow`, per intersection and (banned turns) per link.
#[derive(Clone, Debug)]
pub struct FreeFlowRoutes {
    /// Free-flow time per link.
    pub cost: Vec<f64>,
    /// `node[dest * M + m]`.
    node: Vec<f64>,
    /// `link[dest * L + l]`; empty without banned turns (and without a turn penalty).
    link: Vec<f64>,
    m: usize,
    penalty: TurnPenalty,
}

impl FreeFlowRoutes {
    /// One Dijkstra per destination.
    pub fn new(net: &Network) -> Self {
        Self::with_penalty(net, TurnPenalty::default())
    }

    /// One Dijkstra per destination, each turn paying `penalty`.
    pub fn with_penalty(net: &Network, penalty: TurnPenalty) -> Self {
        let cost: Vec<f64> = net.links().iter().map(|l| l.free_flow_s).collect();
        let mut d = Dijkstra::with_penalty(penalty);
        let m = net.num_intersections();
        let (mut node, mut link) = (Vec::with_capacity(m * m), Vec::new());
        for dest in 0..m {
            let to = d.to_dest(net, IntersectionId::from_index(dest), &cost);
            node.extend_from_slice(to.node);
            link.extend_from_slice(to.link);
        }
        FreeFlowRoutes {
            cost,
            node,
            link,
            m,
            penalty,
        }
    }
    /// The free-flow costs to `dest`.
    pub fn to(&self, dest: IntersectionId) -> ToDest<'_> {
        let m = self.m;
        let l = if self.link.is_empty() {
            0
        } else {
            self.cost.len()
        };
        ToDest {
            node: &self.node[dest.index() * m..][..m],
            link: &self.link[dest.index() * l..][..l],
            penalty: self.penalty,
        }
    }
}

#[cfg(test)]
#[path = "routing_turn_tests.rs"]
mod turn_tests;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::GridSpec;
    use proptest::prelude::*;

    fn brute_force(net: &Network, from: IntersectionId, to: IntersectionId, cost: &[f64]) -> f64 {
        fn go(
            net: &Network,
            at: IntersectionId,
            to: IntersectionId,
            cost: &[f64],
            seen: &mut Vec<bool>,
            acc: f64,
            best: &mut f64,
        ) {
            if at == to {
                *best = best.min(acc);
                return;
            }
            for &l in net.outgoing(at) {
                let next = net.link(l).to;
                if !seen[next.index()] {
                    seen[next.index()] = true;
                    go(net, next, to, cost, seen, acc + cost[l.index()], best);
                    seen[next.index()] = false;
                }
            }
        }
        let mut seen = vec![false; net.num_intersections()];
        seen[from.index()] = true;
        let mut best = f64::INFINITY;
        go(net, from, to, cost, &mut seen, 0.0, &mut best);
        best
    }

    proptest! {
        #[test]
        fn dijkstra_equals_brute_force_on_small_grids(
            rows in 1usize..4, cols in 2usize..4, seed in any::<u64>(),
        ) {
            let net = Network::grid(GridSpec { rows, cols, ..GridSpec::default() }).unwrap();
            let mut rng = crate::model::rng::Rng::new(seed, 0);
            let cost: Vec<f64> = (0..net.num_links()).map(|_| rng.uniform(0.0, 100.0)).collect();
            let mut d = Dijkstra::default();
            let m = net.num_intersections();
            for dest in 0..m {
                let dest = IntersectionId::from_index(dest);
                let dist = d.costs_to(&net, dest, &cost).to_vec();
                for from in 0..m {
                    let from = IntersectionId::from_index(from);
                    let bf = brute_force(&net, from, dest, &cost);
                    prop_assert!((dist[from.index()] - bf).abs() < 1e-9, "{} vs {}", dist[from.index()], bf);
                    if from != dest {
                        let to = ToDest { node: &dist, link: &[], penalty: TurnPenalty::default() };
                        let l = best_next_link(&net, from, None, &cost, to).unwrap();
                        let via = cost[l.index()] + dist[net.link(l).to.index()];
                        prop_assert!((via - bf).abs() < 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn the_free_flow_table_is_symmetric_on_a_grid() {
        let net = Network::grid(GridSpec::default()).unwrap();
        let t = free_flow_table(&net);
        let m = net.num_intersections();
        assert!((t[15] - (3.0 * 433.0 + 3.0 * 250.0) / 13.9).abs() < 1e-9);
        for a in 0..m {
            for b in 0..m {
                assert!((t[a * m + b] - t[b * m + a]).abs() < 1e-9);
            }
        }
    }
}
