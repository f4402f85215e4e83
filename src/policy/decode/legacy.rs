//! TRANSITION ONLY (deleted in the next commit): the two next-hop decoding paths as they were
//! before `policy::decode` — the simulator's `RouteDecoder::next_hop` and `decode_per_vehicle`
//! (src/policy/route_decoding.rs, src/policy/encoding.rs) and the server's
//! `Cell::direction_costs` + `residual_pick`/`masked_argmax` switch + rest-of-route estimate
//! (src/server/state.rs, src/server/ops.rs) — copied verbatim but for type paths, and property
//! tests that the one prepare + pick path decides exactly as each did.

use super::{
    masked_argmax, residual_pick, DirectionCosts, PerVehicleDecoding, RbDecoding, RouteDecoding,
    RouteGuard, SlotDecoder,
};
use crate::model::radio::greedy_by_priority;
use crate::model::routing::DistCache;
use crate::model::{Direction, IntersectionId, LinkEstimate, Network, VehicleId};
use crate::policy::encoding::PER_VEHICLE_ACT_DIM;
use crate::policy::{Action, NextHop, Observation};

fn direction_costs(
    net: &Network,
    at: IntersectionId,
    link_cost: &[f64],
    dist: &[f64],
) -> DirectionCosts {
    let mut c = DirectionCosts {
        through: [f64::INFINITY; 4],
        rest: [f64::INFINITY; 4],
        here: dist[at.index()],
    };
    for d in Direction::ALL {
        if let Some(l) = net.outgoing_in(at, d) {
            c.rest[d.index()] = dist[net.link(l).to.index()];
            c.through[d.index()] = link_cost[l.index()] + c.rest[d.index()];
        }
    }
    c
}

/// The old `policy::route_decoding::RouteDecoder`.
#[derive(Clone, Debug, Default)]
struct RouteDecoder {
    kind: RouteDecoding,
    guard: RouteGuard,
    cost: Vec<f64>,
    dist: DistCache,
}

impl RouteDecoder {
    fn new(kind: RouteDecoding) -> Self {
        RouteDecoder {
            kind,
            ..Default::default()
        }
    }
    fn begin_slot(&mut self, net: &Network, estimates: &[LinkEstimate], slot_s: f64) {
        self.kind.link_costs(net, estimates, slot_s, &mut self.cost);
        self.dist.reset();
    }
    fn direction_costs(
        &mut self,
        net: &Network,
        at: IntersectionId,
        dest: IntersectionId,
    ) -> DirectionCosts {
        assert!(self.kind.is_residual());
        assert_eq!(self.cost.len(), net.num_links());
        let dist = self.dist.to(net, dest, &self.cost);
        direction_costs(net, at, &self.cost, dist)
    }
    fn next_hop(
        &mut self,
        net: &Network,
        at: IntersectionId,
        dest: IntersectionId,
        scores: &[f32],
    ) -> Option<IntersectionId> {
        match self.kind {
            RouteDecoding::Argmax => masked_argmax(net, at, scores),
            RouteDecoding::Residual | RouteDecoding::ResidualAoiAware(_) => {
                let costs = self.direction_costs(net, at, dest);
                residual_pick(net, at, &costs, scores, self.guard)
            }
        }
    }
}

/// The old `decode_per_vehicle`, on the old `RouteDecoder` (`rb` and its guard set).
#[allow(clippy::too_many_arguments)]
fn decode_per_vehicle(
    obs: &Observation<'_>,
    estimates: &[LinkEstimate],
    rows: &[VehicleId],
    waiting: &[Option<IntersectionId>],
    out: &[f32],
    rb: RbDecoding,
    route: &mut RouteDecoder,
    action: &mut Action,
) {
    action.clear();
    if route.kind.is_residual() && waiting.iter().any(Option::is_some) {
        route.begin_slot(obs.network, estimates, obs.bs.config().slot_s);
    }
    let n = obs.bs.vehicles().len();
    let mut priority = vec![f64::NEG_INFINITY; n];
    let mut staleness = vec![0.0; n];
    let mut eligible = vec![false; n];
    for (i, (&v, w)) in rows.iter().zip(waiting).enumerate() {
        let o = &out[i * PER_VEHICLE_ACT_DIM..(i + 1) * PER_VEHICLE_ACT_DIM];
        let veh = obs.bs.vehicle(v);
        if let Some(at) = *w {
            if let Some(next) = route.next_hop(obs.network, at, veh.destination, &o[..4]) {
                action.next_hops.push(NextHop { vehicle: v, next });
            }
        }
        let aoi = obs.bs.aoi(v);
        priority[v.index()] = rb.priority(o[4], aoi);
        staleness[v.index()] = aoi as f64;
        eligible[v.index()] = veh.active;
    }
    greedy_by_priority(
        &priority,
        &staleness,
        &eligible,
        obs.rbs,
        &mut action.grants,
    );
}

/// The old server cell's decoding fields and `Cell::direction_costs`.
#[derive(Default)]
struct ServerCell {
    estimates: Vec<LinkEstimate>,
    slot_s: f64,
    costs: Vec<f64>,
    dist: DistCache,
    route: RouteDecoder,
    route_fresh: bool,
}

impl ServerCell {
    fn refresh_estimates(&mut self, estimates: &[LinkEstimate], slot_s: f64) {
        self.estimates = estimates.to_vec();
        self.slot_s = slot_s;
        self.costs.clear();
        self.costs
            .extend(self.estimates.iter().map(|e| e.travel_time_s.max(0.0)));
        self.dist.reset();
        self.route_fresh = false;
    }
    fn direction_costs(
        &mut self,
        net: &Network,
        kind: RouteDecoding,
        at: IntersectionId,
        dest: IntersectionId,
    ) -> DirectionCosts {
        if kind == RouteDecoding::Residual {
            let dist = self.dist.to(net, dest, &self.costs);
            return direction_costs(net, at, &self.costs, dist);
        }
        if self.route.kind != kind {
            self.route = RouteDecoder::new(kind);
            self.route_fresh = false;
        }
        if !self.route_fresh {
            self.route.begin_slot(net, &self.estimates, self.slot_s);
            self.route_fresh = true;
        }
        self.route.direction_costs(net, at, dest)
    }
    /// `next_hop_untimed`'s steps 1–2 and the rest-of-route estimate of its step 3.
    #[allow(clippy::too_many_arguments)]
    fn next_hop(
        &mut self,
        net: &Network,
        kind: RouteDecoding,
        guard: RouteGuard,
        at: IntersectionId,
        dest: IntersectionId,
        y: &[f32],
    ) -> (Option<IntersectionId>, Option<f64>) {
        let dir_cost = kind
            .is_residual()
            .then(|| self.direction_costs(net, kind, at, dest));
        let pick = |y: &[f32]| match &dir_cost {
            Some(cost) => residual_pick(net, at, cost, y, guard),
            None => masked_argmax(net, at, y),
        };
        let next = pick(&y[..4]);
        let remaining = next.map(|n| self.dist.to(net, dest, &self.costs)[n.index()]);
        (next, remaining)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_grid::{env, estimates, grid};
    use super::super::AoiPenalty;
    use super::*;
    use crate::policy::encoding::{active_rows, Encoder};
    use proptest::prelude::*;

    fn kind(k: u8, lambda: f64) -> RouteDecoding {
        match k % 3 {
            0 => RouteDecoding::Argmax,
            1 => RouteDecoding::Residual,
            _ => RouteDecoding::ResidualAoiAware(AoiPenalty::new(lambda).unwrap()),
        }
    }

    fn guard(downhill: bool) -> RouteGuard {
        if downhill {
            RouteGuard::Downhill
        } else {
            RouteGuard::None
        }
    }

    proptest! {
        /// Two slots of random estimates; in each, random decisions (intersection,
        /// destination, scores, decoding kind — a server may swap its policy between any two).
        #[test]
        fn prepare_and_pick_decide_as_the_old_simulator_and_server_paths(
            t in proptest::collection::vec((-5.0f64..200.0, 0.0f64..80.0), 160),
            decisions in proptest::collection::vec(
                (0usize..25, 0usize..25, proptest::collection::vec(-3.0f32..3.0, 4), 0u8..3, any::<bool>()),
                1..12,
            ),
            lambda in 0.1f64..16.0,
            nan in any::<bool>(),
        ) {
            let net = grid();
            let mut new = SlotDecoder::default();
            let mut server = ServerCell::default();
            for slot in 0..2 {
                let tt: Vec<f64> = t[slot * 80..(slot + 1) * 80].iter().map(|x| x.0).collect();
                let mut est = estimates(&net, &tt);
                for (e, x) in est.iter_mut().zip(&t[slot * 80..]) {
                    e.aoi_sum_slots = x.1;
                }
                new.begin_slot(&net, &est, 0.1);
                server.refresh_estimates(&est, 0.1);
                for (i, (at, dest, o, k, downhill)) in decisions.iter().enumerate() {
                    let (at, dest) = (IntersectionId::from_index(*at), IntersectionId::from_index(*dest));
                    let mut o = o.clone();
                    if nan && i % 3 == 0 {
                        o[i % 4] = f32::NAN;
                    }
                    let (k, g) = (kind(*k, lambda), guard(*downhill));
                    let prepared = new.prepare(&net, k, at, dest);
                    let got = prepared.pick(&net, &o, g);
                    let remaining = got.map(|n| new.travel_time_to_go(&net, n, dest));
                    let mut sim = RouteDecoder::new(k);
                    sim.guard = g;
                    sim.begin_slot(&net, &est, 0.1);
                    prop_assert_eq!(got, sim.next_hop(&net, at, dest, &o));
                    let (want, want_remaining) = server.next_hop(&net, k, g, at, dest, &o);
                    prop_assert_eq!(got, want);
                    prop_assert_eq!(
                        remaining.map(f64::to_bits),
                        want_remaining.map(f64::to_bits)
                    );
                }
            }
        }

        /// Forty slots of the default scenario under random actor outputs: the same actions.
        #[test]
        fn decode_per_vehicle_acts_as_before(
            seed in 0u64..1000,
            k in 0u8..3,
            lambda in 0.5f64..12.0,
            downhill in any::<bool>(),
            weighted in any::<bool>(),
        ) {
            let rb = if weighted { RbDecoding::AoiWeighted } else { RbDecoding::Priority };
            let (k, g) = (kind(k, lambda), guard(downhill));
            let mut e = env();
            let scales = e.scenario().reward_scales(e.network());
            let mut enc = Encoder::new(e.network(), scales);
            let mut dec = PerVehicleDecoding::new(rb, k).with_route_guard(g);
            let mut old = RouteDecoder::new(k);
            old.guard = g;
            let mut rng = crate::model::rng::Rng::new(seed, 7);
            let (mut a, mut b) = (Action::default(), Action::default());
            for _ in 0..40 {
                let obs = e.observation();
                enc.refresh(&obs);
                let (rows, waiting) = active_rows(&obs);
                let out: Vec<f32> = (0..rows.len() * PER_VEHICLE_ACT_DIM)
                    .map(|_| rng.uniform(-1.0, 1.0) as f32)
                    .collect();
                let est = enc.estimates();
                super::super::decode_per_vehicle(&obs, est, &rows, &waiting, &out, &mut dec, &mut a);
                decode_per_vehicle(&obs, est, &rows, &waiting, &out, rb, &mut old, &mut b);
                prop_assert_eq!(&a, &b);
                e.step(&a).unwrap();
            }
        }
    }
}
