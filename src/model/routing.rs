//! Shortest paths on the road graph for the analytic routers.
//!
//! Routers re-plan at every intersection, so what they need is "the cost to the destination from
//! every intersection" for a given link-cost vector: one reverse Dijkstra from the destination
//! (roads are bidirectional, so the links into `m` are the reverses of the links out of `m`).
//! The next hop is then the out-link minimising `cost(l) + dist(to(l))`, ties broken in N, E, S,
//! W order so decisions are deterministic. Buffers are reused across calls.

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

/// Reusable Dijkstra state.
#[derive(Clone, Debug, Default)]
pub struct Dijkstra {
    heap: BinaryHeap<Entry>,
    dist: Vec<f64>,
}

impl Dijkstra {
    /// Fills and returns the cost from every intersection to `dest` under `cost[link]`
    /// (non-negative). Unreachable intersections get `f64::INFINITY`.
    pub fn costs_to(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) -> &[f64] {
        debug_assert_eq!(cost.len(), net.num_links());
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
        &self.dist
    }
}

/// Costs-to-destination under one link-cost vector, each destination's computed once and kept
/// until [`DistCache::reset`] (a slot's worth of decisions shares them; buffers are reused).
#[derive(Clone, Debug, Default)]
pub struct DistCache {
    sp: Dijkstra,
    entries: Vec<(IntersectionId, Vec<f64>)>,
    used: usize,
}

impl DistCache {
    /// Forgets every destination (call when the link costs change).
    pub fn reset(&mut self) {
        self.used = 0;
    }

    /// The cost from every intersection to `dest` under `cost` (the same `cost` since the last
    /// reset).
    pub fn to(&mut self, net: &Network, dest: IntersectionId, cost: &[f64]) -> &[f64] {
        let pos = match self.entries[..self.used]
            .iter()
            .position(|(d, _)| *d == dest)
        {
            Some(p) => p,
            None => {
                let dist = self.sp.costs_to(net, dest, cost);
                if self.used == self.entries.len() {
                    self.entries.push((dest, Vec::new()));
                }
                let slot = &mut self.entries[self.used];
                slot.0 = dest;
                slot.1.clear();
                slot.1.extend_from_slice(dist);
                self.used += 1;
                self.used - 1
            }
        };
        &self.entries[pos].1
    }
}

/// The best out-link of `at` given costs-to-destination `dist` and link costs.
pub fn best_next_link(
    net: &Network,
    at: IntersectionId,
    cost: &[f64],
    dist: &[f64],
) -> Option<LinkId> {
    let mut best: Option<(f64, LinkId)> = None;
    for &l in net.outgoing(at) {
        let c = cost[l.index()] + dist[net.link(l).to.index()];
        if best.is_none_or(|(b, _)| c < b) {
            best = Some((c, l));
        }
    }
    best.map(|(_, l)| l)
}

/// All-pairs free-flow time to each destination, `table[dest * M + from]` (static routing data).
pub fn free_flow_table(net: &Network) -> Vec<f64> {
    let cost: Vec<f64> = net.links().iter().map(|l| l.free_flow_s).collect();
    let mut d = Dijkstra::default();
    let m = net.num_intersections();
    let mut table = Vec::with_capacity(m * m);
    for dest in 0..m {
        table.extend_from_slice(d.costs_to(net, IntersectionId::from_index(dest), &cost));
    }
    table
}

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
                        let l = best_next_link(&net, from, &cost, &dist).unwrap();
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
