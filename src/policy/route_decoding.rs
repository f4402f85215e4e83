//! How a per-vehicle actor's four direction scores become a next hop.
//!
//! - `argmax` (the paper's, §III): the feasible direction with the highest score.
//! - `residual`: the scores are a learned correction to the travel-time router. Each feasible
//!   out-link `l` of the decision intersection costs `c_l = T̂_l + D̂(to(l))` — the BS's
//!   estimate of the link plus the T̂-shortest time on from its end (Dijkstra on T̂, what the
//!   analytic `travel-time` router minimises) — and the hop is `argmin_l c_l · e^{−o_l}`. An
//!   actor that outputs 0 routes exactly like the `travel-time` router; the learned part can
//!   make a direction look up to e ≈ 2.7× cheaper or dearer, e.g. to avoid a link whose T̂ is
//!   stale. It is residual policy learning (Silver et al. 2018, "Residual Policy Learning"),
//!   the routing counterpart of the `aoi-weighted` RB decoding: a learned router starts from a
//!   router that brings every CV home instead of from a random walk.
//! - `residual-aoi-aware:λ`: the same correction on top of the `aoi-aware` router instead —
//!   the link cost is `T̂_l · (1 + λ · A_l·slot_s / ft_l)` (`policy::routers`), so an actor
//!   that outputs 0 routes like `aoi-aware` at this λ. λ belongs to the policy (saved in its
//!   file), not to the scenario's `policy.aoi_penalty`: the learned correction was trained
//!   against this base.
//!
//! A [`RouteGuard`] can narrow the directions a residual decoding picks from
//! (`policy::route_guard`).
//!
//! Pure: no I/O, no tch. The per-destination distances are computed once per slot and cached.

use super::route_guard::RouteGuard;
use crate::model::routing::DistCache;
use crate::model::{Direction, IntersectionId, LinkEstimate, Network};
use serde::{Deserialize, Serialize};

/// The `aoi-aware` penalty λ of a `residual-aoi-aware` decoding: finite and > 0 (λ = 0 is
/// `residual`). Compared by value; NaN cannot be built, so equality is total.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct AoiPenalty(f64);

impl AoiPenalty {
    pub fn new(lambda: f64) -> Result<Self, String> {
        if lambda.is_finite() && lambda > 0.0 {
            Ok(AoiPenalty(lambda))
        } else {
            Err(format!(
                "the residual-aoi-aware penalty must be finite and > 0, got {lambda} (0 is `residual`)"
            ))
        }
    }

    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for AoiPenalty {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, String> {
        AoiPenalty::new(v)
    }
}

impl From<AoiPenalty> for f64 {
    fn from(p: AoiPenalty) -> f64 {
        p.0
    }
}

impl PartialEq for AoiPenalty {
    fn eq(&self, other: &Self) -> bool {
        self.0.to_bits() == other.0.to_bits()
    }
}

impl Eq for AoiPenalty {}

/// Which next-hop decoding a per-vehicle policy uses (saved in its policy file).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RouteDecoding {
    /// The paper's masked argmax over the four scores. Files written before the choice existed
    /// used it.
    #[default]
    Argmax,
    /// `argmin c_l · e^{−o_l}` with `c_l` the T̂ route cost through `l` (module docs).
    Residual,
    /// `residual` with `c_l` the `aoi-aware` route cost at this λ (module docs).
    ResidualAoiAware(AoiPenalty),
}

impl RouteDecoding {
    /// The decoding's family name (`argmax`, `residual`, `residual-aoi-aware`); `Display`
    /// adds the λ.
    pub fn name(self) -> &'static str {
        match self {
            RouteDecoding::Argmax => "argmax",
            RouteDecoding::Residual => "residual",
            RouteDecoding::ResidualAoiAware(_) => "residual-aoi-aware",
        }
    }

    /// Whether the scores correct an analytic router (an output of 0 is that router's hop).
    pub fn is_residual(self) -> bool {
        !matches!(self, RouteDecoding::Argmax)
    }

    /// The link costs the residual decodings route on, from the slot's estimates (`out` is
    /// cleared first; left empty under `argmax`). Negative costs count as 0.
    pub fn link_costs(
        self,
        net: &Network,
        estimates: &[LinkEstimate],
        slot_s: f64,
        out: &mut Vec<f64>,
    ) {
        out.clear();
        match self {
            RouteDecoding::Argmax => {}
            RouteDecoding::Residual => {
                out.extend(estimates.iter().map(|e| e.travel_time_s.max(0.0)));
            }
            RouteDecoding::ResidualAoiAware(lambda) => {
                let lambda = lambda.get();
                out.extend(estimates.iter().zip(net.links()).map(|(e, l)| {
                    super::routers::aoi_aware_cost(e, l.free_flow_s, lambda, slot_s).max(0.0)
                }));
            }
        }
    }
}

impl std::fmt::Display for RouteDecoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RouteDecoding::ResidualAoiAware(l) => write!(f, "residual-aoi-aware:{}", l.get()),
            other => f.write_str(other.name()),
        }
    }
}

impl std::str::FromStr for RouteDecoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "argmax" => Ok(RouteDecoding::Argmax),
            "residual" => Ok(RouteDecoding::Residual),
            "residual-aoi-aware" => Err(
                "residual-aoi-aware needs its penalty: residual-aoi-aware:LAMBDA (e.g. residual-aoi-aware:8)"
                    .into(),
            ),
            _ => match s.strip_prefix("residual-aoi-aware:") {
                Some(l) => {
                    let lambda: f64 = l.parse().map_err(|_| {
                        format!("residual-aoi-aware penalty {l:?} is not a number")
                    })?;
                    AoiPenalty::new(lambda).map(RouteDecoding::ResidualAoiAware)
                }
                None => Err(format!(
                    "unknown route decoding {s:?} (expected argmax, residual or residual-aoi-aware:LAMBDA)"
                )),
            },
        }
    }
}

/// Decodes direction scores into next hops; owns the per-slot Dijkstra cache `residual` needs.
#[derive(Clone, Debug, Default)]
pub struct RouteDecoder {
    kind: RouteDecoding,
    guard: RouteGuard,
    cost: Vec<f64>,
    /// T̂ cost to each destination asked this slot, from every intersection.
    dist: DistCache,
}

impl RouteDecoder {
    pub fn new(kind: RouteDecoding) -> Self {
        RouteDecoder {
            kind,
            ..Default::default()
        }
    }

    pub fn kind(&self) -> RouteDecoding {
        self.kind
    }

    /// The guard a residual decoding applies (`none` unless set; ignored under `argmax`).
    pub fn guard(&self) -> RouteGuard {
        self.guard
    }

    pub fn set_guard(&mut self, guard: RouteGuard) {
        self.guard = guard;
    }

    /// Starts a slot: `estimates` are the BS's link estimates the slot's encoding used,
    /// `slot_s` the slot length (the `aoi-aware` cost's AoI is in slots).
    pub fn begin_slot(&mut self, net: &Network, estimates: &[LinkEstimate], slot_s: f64) {
        self.kind.link_costs(net, estimates, slot_s, &mut self.cost);
        self.dist.reset();
    }

    /// The residual route cost through each direction out of `at` for a CV bound for `dest`
    /// ([`direction_costs`] on this slot's costs), for a caller that picks later (the server
    /// infers off its cell lock). Needs a residual kind and [`RouteDecoder::begin_slot`].
    pub fn direction_costs(
        &mut self,
        net: &Network,
        at: IntersectionId,
        dest: IntersectionId,
    ) -> DirectionCosts {
        assert!(
            self.kind.is_residual(),
            "direction costs of a residual decoding"
        );
        assert_eq!(
            self.cost.len(),
            net.num_links(),
            "RouteDecoder::begin_slot not called"
        );
        let dist = self.dist.to(net, dest, &self.cost);
        direction_costs(net, at, &self.cost, dist)
    }

    /// The next intersection for a CV at `at` bound for `dest` with direction scores
    /// `scores[..4]` (N, E, S, W). NaN scores rank lowest; ties go N, E, S, W. `None` only if
    /// `at` has no outgoing link.
    pub fn next_hop(
        &mut self,
        net: &Network,
        at: IntersectionId,
        dest: IntersectionId,
        scores: &[f32],
    ) -> Option<IntersectionId> {
        match self.kind {
            RouteDecoding::Argmax => super::encoding::masked_argmax(net, at, scores),
            RouteDecoding::Residual | RouteDecoding::ResidualAoiAware(_) => {
                let costs = self.direction_costs(net, at, dest);
                residual_pick(net, at, &costs, scores, self.guard)
            }
        }
    }
}

/// What a residual pick at one intersection needs: per direction (N, E, S, W) the route cost
/// through it and the base router's cost-to-go from its end, and the cost-to-go from the
/// intersection itself (for the [`RouteGuard`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionCosts {
    /// `link_cost[l] + dist[to(l)]`; infinite where there is no link.
    pub through: [f64; 4],
    /// `dist[to(l)]`; infinite where there is no link.
    pub rest: [f64; 4],
    /// `dist[at]`.
    pub here: f64,
}

/// The route costs out of `at` on `link_cost` (the decoding's base costs), with `dist` the
/// `link_cost`-shortest cost from every intersection to the destination.
pub fn direction_costs(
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

/// The residual pick at `at`: the feasible direction `guard` admits minimising
/// `through[d]·e^{−o_d}` (NaN scores rank lowest; ties go N, E, S, W). Shared by the
/// simulator's decoder and the server, which computes the costs under its cell lock and picks
/// off it.
pub fn residual_pick(
    net: &Network,
    at: IntersectionId,
    costs: &DirectionCosts,
    scores: &[f32],
    guard: RouteGuard,
) -> Option<IntersectionId> {
    assert!(scores.len() >= 4, "four direction scores");
    let admitted = guard.admitted(costs);
    let mut best: Option<(f64, IntersectionId)> = None;
    for d in Direction::ALL {
        let Some(l) = net.outgoing_in(at, d) else {
            continue;
        };
        if !admitted[d.index()] {
            continue;
        }
        let o = scores[d.index()];
        let scale = if o.is_nan() {
            f64::INFINITY
        } else {
            (-f64::from(o)).exp()
        };
        let k = costs.through[d.index()] * scale;
        if best.is_none_or(|(b, _)| k < b) {
            best = Some((k, net.link(l).to));
        }
    }
    best.map(|(_, to)| to)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::GridSpec;
    use crate::model::routing::{best_next_link, Dijkstra};
    use proptest::prelude::*;

    /// 5 × 5 with square blocks: 25 intersections, 80 links; id = row · 5 + column, north is
    /// the next row.
    fn grid() -> Network {
        Network::grid(GridSpec {
            rows: 5,
            cols: 5,
            block_x_m: 250.0,
            block_y_m: 250.0,
            ..GridSpec::default()
        })
        .expect("grid")
    }

    fn estimates(net: &Network, t: &[f64]) -> Vec<LinkEstimate> {
        net.links()
            .iter()
            .zip(t)
            .map(|(l, &tt)| LinkEstimate {
                flow: 0.0,
                capacity: l.capacity,
                travel_time_s: tt,
                travel_time_std_s: 0.0,
                aoi_sum_slots: 0.0,
                mean_aoi_s: 0.0,
            })
            .collect()
    }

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
            let mut dec = RouteDecoder::new(RouteDecoding::Residual);
            dec.begin_slot(&net, &est, 0.1);
            let (at, dest) = (IntersectionId::from_index(at), IntersectionId::from_index(dest));
            let got = dec.next_hop(&net, at, dest, &[0.0; 4]);
            let mut sp = Dijkstra::default();
            let dist = sp.costs_to(&net, dest, &t).to_vec();
            let want = best_next_link(&net, at, &t, &dist).map(|l| net.link(l).to);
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
            let mut dec = RouteDecoder::new(RouteDecoding::Residual);
            dec.begin_slot(&net, &estimates(&net, &t), 0.1);
            let at = IntersectionId::from_index(at);
            let next = dec.next_hop(&net, at, IntersectionId::from_index(dest), &o)
                .expect("every grid intersection has an out-link");
            prop_assert!(net.outgoing(at).iter().any(|&l| net.link(l).to == next));
        }
    }

    proptest! {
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
            let mut guarded = RouteDecoder::new(RouteDecoding::Residual);
            guarded.set_guard(RouteGuard::Downhill);
            guarded.begin_slot(&net, &est, 0.1);
            let next = guarded.next_hop(&net, at, dest, &o).expect("a hop");
            let dist = Dijkstra::default().costs_to(&net, dest, &t).to_vec();
            prop_assert!(dist[next.index()] < dist[at.index()]);
            let mut plain = RouteDecoder::new(RouteDecoding::Residual);
            plain.begin_slot(&net, &est, 0.1);
            prop_assert_eq!(
                guarded.next_hop(&net, at, dest, &[0.0; 4]),
                plain.next_hop(&net, at, dest, &[0.0; 4])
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
        let mut dec = RouteDecoder::new(RouteDecoding::Residual);
        dec.begin_slot(&net, &estimates(&net, &vec![10.0; net.num_links()]), 0.1);
        let to = |d: Direction| net.link(net.outgoing_in(at, d).expect("link")).to;
        let away = [1.0, -1.0, 0.0, 0.0];
        assert_eq!(
            dec.next_hop(&net, at, dest, &away),
            Some(to(Direction::North))
        );
        dec.set_guard(RouteGuard::Downhill);
        assert_eq!(
            dec.next_hop(&net, at, dest, &away),
            Some(to(Direction::East))
        );
    }

    #[test]
    fn a_high_score_overrides_a_cheaper_direction_only_within_a_factor_e_squared() {
        let net = grid();
        let at = IntersectionId::from_index(12);
        let dest = IntersectionId::from_index(14);
        let mut dec = RouteDecoder::new(RouteDecoding::Residual);
        dec.begin_slot(&net, &estimates(&net, &vec![10.0; net.num_links()]), 0.1);
        let east = net
            .link(net.outgoing_in(at, Direction::East).expect("east"))
            .to;
        let north = net
            .link(net.outgoing_in(at, Direction::North).expect("north"))
            .to;
        assert_eq!(dec.next_hop(&net, at, dest, &[0.0; 4]), Some(east));
        // North costs 40 s to the destination, east 20 s: e^{-1}·40 < e^{1}·20.
        assert_eq!(
            dec.next_hop(&net, at, dest, &[1.0, -1.0, 0.0, 0.0]),
            Some(north)
        );
        // e^{-0.3}·40 ≈ 29.6 is still dearer than 20; a NaN score never wins.
        assert_eq!(
            dec.next_hop(&net, at, dest, &[0.3, 0.0, 0.0, 0.0]),
            Some(east)
        );
        assert_eq!(
            dec.next_hop(&net, at, dest, &[f32::NAN, 0.0, 0.0, 0.0]),
            Some(east)
        );
    }

    #[test]
    fn argmax_is_the_papers_masked_argmax() {
        let net = grid();
        let at = IntersectionId::from_index(12);
        let mut dec = RouteDecoder::new(RouteDecoding::Argmax);
        let s = [0.1, 0.9, -0.2, 0.3];
        assert_eq!(
            dec.next_hop(&net, at, IntersectionId::from_index(0), &s),
            super::super::encoding::masked_argmax(&net, at, &s)
        );
    }

    #[test]
    fn names_round_trip_and_an_unknown_one_is_named() {
        let aoi = RouteDecoding::ResidualAoiAware(AoiPenalty::new(8.0).unwrap());
        for k in [RouteDecoding::Argmax, RouteDecoding::Residual, aoi] {
            assert_eq!(k.to_string().parse::<RouteDecoding>(), Ok(k));
        }
        assert_eq!(aoi.to_string(), "residual-aoi-aware:8");
        let err = "dijkstra".parse::<RouteDecoding>().unwrap_err();
        assert!(err.contains("\"dijkstra\""), "{err}");
    }

    #[test]
    fn a_residual_aoi_aware_decoding_without_a_usable_penalty_is_refused_by_name() {
        for (s, says) in [
            ("residual-aoi-aware", "needs its penalty"),
            ("residual-aoi-aware:x", "\"x\" is not a number"),
            ("residual-aoi-aware:0", "> 0"),
            ("residual-aoi-aware:-2", "> 0"),
            ("residual-aoi-aware:NaN", "finite"),
            ("residual-aoi-aware:inf", "finite"),
        ] {
            let err = s.parse::<RouteDecoding>().unwrap_err();
            assert!(err.contains(says), "{s}: {err}");
        }
    }

    #[test]
    fn the_decoding_is_stored_as_json_old_names_still_read_and_a_bad_penalty_is_refused() {
        let aoi = RouteDecoding::ResidualAoiAware(AoiPenalty::new(2.5).unwrap());
        let json = serde_json::to_string(&aoi).unwrap();
        assert_eq!(json, r#"{"residual-aoi-aware":2.5}"#);
        assert_eq!(serde_json::from_str::<RouteDecoding>(&json).unwrap(), aoi);
        assert_eq!(
            serde_json::from_str::<RouteDecoding>(r#""residual""#).unwrap(),
            RouteDecoding::Residual
        );
        let err = serde_json::from_str::<RouteDecoding>(r#"{"residual-aoi-aware":-1.0}"#)
            .unwrap_err()
            .to_string();
        assert!(err.contains("> 0"), "{err}");
    }

    #[test]
    fn the_aoi_aware_cost_is_the_estimate_scaled_by_its_links_relative_unseen_time() {
        let net = grid();
        let mut est = estimates(&net, &vec![10.0; net.num_links()]);
        est[3].aoi_sum_slots = 50.0; // 5 s unseen at 0.1 s slots
        let ft = net.links()[3].free_flow_s;
        let mut cost = Vec::new();
        RouteDecoding::ResidualAoiAware(AoiPenalty::new(2.0).unwrap())
            .link_costs(&net, &est, 0.1, &mut cost);
        assert!((cost[3] - 10.0 * (1.0 + 2.0 * 5.0 / ft)).abs() < 1e-9);
        assert!(cost.iter().enumerate().all(|(i, &c)| i == 3 || c == 10.0));
        RouteDecoding::Residual.link_costs(&net, &est, 0.1, &mut cost);
        assert!(cost.iter().all(|&c| c == 10.0));
        RouteDecoding::Argmax.link_costs(&net, &est, 0.1, &mut cost);
        assert!(cost.is_empty());
    }
}
