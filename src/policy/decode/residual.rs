//! Residual next-hop decoding: the four direction scores as a learned correction to an
//! analytic router.
//!
//! The paper (§III-A) maps the direction outputs to a next hop by an argmax; this is our
//! alternative to it, in the same place. Each feasible out-link `l` of the decision
//! intersection costs `c_l = cost_l + D(to(l))` — the base router's link cost plus its
//! shortest cost on from the link's end — and the hop is `argmin_l c_l · e^{−o_l}`:
//!
//! - `residual`: the base is the `travel-time` router, `cost_l = max(T̂_l, 0)` (Dijkstra on
//!   T̂, §II-A eq. 3 on the BS's estimates);
//! - `residual-aoi-aware:λ`: the base is the `aoi-aware` router at this λ,
//!   `cost_l = T̂_l · (1 + λ · A_l·slot_s / ft_l)` (`policy::routers`). λ belongs to the policy
//!   (saved in its file), not to the scenario's `policy.aoi_penalty`: the learned correction
//!   was trained against this base.
//!
//! An actor that outputs 0 routes exactly like its base router; the learned part can make a
//! direction look up to e ≈ 2.7× cheaper or dearer, e.g. to avoid a link whose T̂ is stale. It
//! is residual policy learning (Silver et al. 2018, "Residual Policy Learning"), the routing
//! counterpart of the `aoi-weighted` RB decoding: a learned router starts from a router that
//! brings every CV home instead of from a random walk. A `RouteGuard` can narrow the directions
//! it picks from (`decode::guard`). Pure: no I/O, no tch.

use super::costs::DirectionCosts;
use super::guard::RouteGuard;
use super::route::RouteDecoding;
use crate::model::routing::DistCache;
use crate::model::{IntersectionId, LinkEstimate, LinkId, Network};

/// The residual pick among a decision's `slots` (its candidate out-links, `policy::slots`;
/// `scores[k]` is slot `k`'s): the filled slot `guard` admits minimising
/// `through[k]·e^{−o_k}` (NaN scores rank lowest; ties go to the earlier slot — N, E, S, W
/// under the compass layout). Needs only the costs, so the server can pick off its cell lock.
/// `None` only if every slot is empty.
pub fn residual_pick(
    net: &Network,
    slots: &[Option<LinkId>],
    costs: &DirectionCosts,
    scores: &[f32],
    guard: RouteGuard,
) -> Option<IntersectionId> {
    assert!(scores.len() >= slots.len(), "a score per slot");
    let admitted = guard.admitted(costs);
    let mut best: Option<(f64, IntersectionId)> = None;
    for (k, l) in slots.iter().enumerate() {
        let Some(l) = *l else {
            continue;
        };
        if !admitted[k] {
            continue;
        }
        let o = scores[k];
        let scale = if o.is_nan() {
            f64::INFINITY
        } else {
            (-f64::from(o)).exp()
        };
        let key = costs.through[k] * scale;
        if best.is_none_or(|(b, _)| key < b) {
            best = Some((key, net.link(l).to));
        }
    }
    best.map(|(_, to)| to)
}

#[derive(Clone, Debug, Default)]
pub(super) struct ResidualBase {
    kind: RouteDecoding,
    cost: Vec<f64>,
    /// Cost to each destination asked this slot, from every intersection.
    dist: DistCache,
}

impl ResidualBase {
    /// Which decoding's base it holds (the costs of the last [`ResidualBase::begin`]).
    pub(super) fn kind(&self) -> RouteDecoding {
        self.kind
    }

    /// Starts a slot for `kind` on `estimates` (`slot_s`: the `aoi-aware` cost's AoI is in
    /// slots).
    pub(super) fn begin(
        &mut self,
        kind: RouteDecoding,
        net: &Network,
        estimates: &[LinkEstimate],
        slot_s: f64,
    ) {
        self.kind = kind;
        kind.link_costs(net, estimates, slot_s, &mut self.cost);
        self.dist.reset();
    }

    /// The base cost to `dest` this slot from `from`, for a CV that arrived there by `came`
    /// (its turns bind) or stands there (`None`).
    pub(super) fn cost_after(
        &mut self,
        net: &Network,
        from: IntersectionId,
        came: Option<LinkId>,
        dest: IntersectionId,
    ) -> f64 {
        self.assert_begun(net);
        let to = self.dist.to_dest(net, dest, &self.cost);
        to.from(net, from, came)
    }

    fn assert_begun(&self, net: &Network) {
        assert_eq!(
            self.cost.len(),
            net.num_links(),
            "SlotDecoder::begin_slot not called"
        );
    }

    /// The route cost through each direction out of `at` for a CV that came by `came`, bound
    /// for `dest`.
    pub(super) fn direction_costs(
        &mut self,
        net: &Network,
        at: IntersectionId,
        came: Option<LinkId>,
        slots: &[Option<LinkId>],
        dest: IntersectionId,
    ) -> DirectionCosts {
        self.assert_begun(net);
        let to = self.dist.to_dest(net, dest, &self.cost);
        DirectionCosts::out_of(net, at, came, slots, &self.cost, to)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_grid::{estimates, grid};
    use super::super::SlotDecoder;
    use super::*;
    use crate::model::routing::{best_next_link, Dijkstra};
    use crate::model::Direction;
    use crate::policy::slots::SlotLayout;
    use proptest::prelude::*;

    const RESIDUAL: RouteDecoding = RouteDecoding::Residual;

    proptest! {
        #[test]
        fn a_zero_output_routes_like_dijkstra_on_the_estimates(
            t in proptest::collection::vec(1.0f64..200.0, 80),
            at in 0usize..25,
            dest in 0usize..25,
        ) {
            let net = grid();
            prop_assume!(t.len() == net.num_links());
            let est = estimates(&net, &t);
            let mut dec = SlotDecoder::default();
            dec.begin_slot(&net, &est, 0.1);
            let (at, dest) = (IntersectionId::from_index(at), IntersectionId::from_index(dest));
            let got = dec.prepare(&net, RESIDUAL, at, None, dest, SlotLayout::Compass).pick(&net, &[0.0; 4], RouteGuard::None);
            let mut sp = Dijkstra::default();
            let to = sp.to_dest(&net, dest, &t);
            let want = best_next_link(&net, at, None, &t, to).map(|l| net.link(l).to);
            prop_assert_eq!(got, want);
        }

        #[test]
        fn a_residual_hop_is_always_adjacent(
            t in proptest::collection::vec(1.0f64..200.0, 80),
            o in proptest::collection::vec(-1.0f32..1.0, 4),
            at in 0usize..25,
            dest in 0usize..25,
        ) {
            let net = grid();
            prop_assume!(t.len() == net.num_links());
            let mut dec = SlotDecoder::default();
            dec.begin_slot(&net, &estimates(&net, &t), 0.1);
            let at = IntersectionId::from_index(at);
            let next = dec
                .prepare(&net, RESIDUAL, at, None, IntersectionId::from_index(dest), SlotLayout::Compass)
                .pick(&net, &o, RouteGuard::None)
                .expect("every grid intersection has an out-link");
            prop_assert!(net.outgoing(at).iter().any(|&l| net.link(l).to == next));
        }

        #[test]
        fn a_downhill_guarded_hop_always_lowers_the_cost_to_go_and_a_zero_output_is_unchanged(
            t in proptest::collection::vec(1.0f64..200.0, 80),
            o in proptest::collection::vec(-1.0f32..1.0, 4),
            at in 0usize..25,
            dest in 0usize..25,
        ) {
            prop_assume!(at != dest);
            let net = grid();
            let est = estimates(&net, &t);
            let (at, dest) = (IntersectionId::from_index(at), IntersectionId::from_index(dest));
            let mut dec = SlotDecoder::default();
            dec.begin_slot(&net, &est, 0.1);
            let p = dec.prepare(&net, RESIDUAL, at, None, dest, SlotLayout::Compass);
            let next = p.pick(&net, &o, RouteGuard::Downhill).expect("a hop");
            let dist = Dijkstra::default().costs_to(&net, dest, &t).to_vec();
            prop_assert!(dist[next.index()] < dist[at.index()]);
            prop_assert_eq!(
                p.pick(&net, &[0.0; 4], RouteGuard::Downhill),
                p.pick(&net, &[0.0; 4], RouteGuard::None)
            );
        }
    }

    #[test]
    fn the_downhill_guard_stops_the_u_turn_a_high_score_would_take_near_the_destination() {
        let net = grid();
        // At 13, one block west of the destination 14: east costs 10 s, north (a detour of
        // three blocks) 30 s, within the factor e² a score can bridge.
        let (at, dest) = (
            IntersectionId::from_index(13),
            IntersectionId::from_index(14),
        );
        let mut dec = SlotDecoder::default();
        dec.begin_slot(&net, &estimates(&net, &vec![10.0; net.num_links()]), 0.1);
        let to = |d: Direction| net.link(net.outgoing_in(at, d).expect("link")).to;
        let away = [1.0, -1.0, 0.0, 0.0];
        let p = dec.prepare(&net, RESIDUAL, at, None, dest, SlotLayout::Compass);
        assert_eq!(
            p.pick(&net, &away, RouteGuard::None),
            Some(to(Direction::North))
        );
        assert_eq!(
            p.pick(&net, &away, RouteGuard::Downhill),
            Some(to(Direction::East))
        );
    }

    #[test]
    fn a_high_score_overrides_a_cheaper_direction_only_within_a_factor_e_squared() {
        let net = grid();
        let at = IntersectionId::from_index(12);
        let dest = IntersectionId::from_index(14);
        let mut dec = SlotDecoder::default();
        dec.begin_slot(&net, &estimates(&net, &vec![10.0; net.num_links()]), 0.1);
        let east = net
            .link(net.outgoing_in(at, Direction::East).expect("east"))
            .to;
        let north = net
            .link(net.outgoing_in(at, Direction::North).expect("north"))
            .to;
        let mut hop = |o: [f32; 4]| {
            dec.prepare(&net, RESIDUAL, at, None, dest, SlotLayout::Compass)
                .pick(&net, &o, RouteGuard::None)
        };
        assert_eq!(hop([0.0; 4]), Some(east));
        // North costs 40 s to the destination, east 20 s: e^{-1}·40 < e^{1}·20.
        assert_eq!(hop([1.0, -1.0, 0.0, 0.0]), Some(north));
        // e^{-0.3}·40 ≈ 29.6 is still dearer than 20; a NaN score never wins.
        assert_eq!(hop([0.3, 0.0, 0.0, 0.0]), Some(east));
        assert_eq!(hop([f32::NAN, 0.0, 0.0, 0.0]), Some(east));
    }
}
