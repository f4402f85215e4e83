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
//!
//! Pure: no I/O, no tch. The per-destination distances are computed once per slot and cached.

use crate::model::routing::DistCache;
use crate::model::{Direction, IntersectionId, LinkEstimate, Network};
use serde::{Deserialize, Serialize};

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
}

impl RouteDecoding {
    /// The CLI and file name of the decoding.
    pub fn name(self) -> &'static str {
        match self {
            RouteDecoding::Argmax => "argmax",
            RouteDecoding::Residual => "residual",
        }
    }
}

impl std::str::FromStr for RouteDecoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "argmax" => Ok(RouteDecoding::Argmax),
            "residual" => Ok(RouteDecoding::Residual),
            _ => Err(format!(
                "unknown route decoding {s:?} (expected argmax or residual)"
            )),
        }
    }
}

/// Decodes direction scores into next hops; owns the per-slot Dijkstra cache `residual` needs.
#[derive(Clone, Debug, Default)]
pub struct RouteDecoder {
    kind: RouteDecoding,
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

    /// Starts a slot: `estimates` are the BS's link estimates the slot's encoding used.
    pub fn begin_slot(&mut self, estimates: &[LinkEstimate]) {
        self.cost.clear();
        self.cost.extend(estimates.iter().map(|e| e.travel_time_s));
        self.dist.reset();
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
            RouteDecoding::Residual => {
                assert_eq!(
                    self.cost.len(),
                    net.num_links(),
                    "RouteDecoder::begin_slot not called"
                );
                let dist = self.dist.to(net, dest, &self.cost);
                let dir_cost = direction_costs(net, at, &self.cost, dist);
                residual_pick(net, at, &dir_cost, scores)
            }
        }
    }
}

/// The T̂ route cost through each direction out of `at`, `link_cost[l] + dist[to(l)]` (N, E,
/// S, W; infinite where there is no link), with `dist` the `link_cost`-shortest cost from every
/// intersection to the destination.
pub fn direction_costs(
    net: &Network,
    at: IntersectionId,
    link_cost: &[f64],
    dist: &[f64],
) -> [f64; 4] {
    Direction::ALL.map(|d| match net.outgoing_in(at, d) {
        Some(l) => link_cost[l.index()] + dist[net.link(l).to.index()],
        None => f64::INFINITY,
    })
}

/// The residual pick at `at`: the feasible direction minimising `dir_cost[d]·e^{−o_d}` (NaN
/// scores rank lowest; ties go N, E, S, W). Shared by the simulator's decoder and the server,
/// which computes `dir_cost` under its cell lock and picks off it.
pub fn residual_pick(
    net: &Network,
    at: IntersectionId,
    dir_cost: &[f64; 4],
    scores: &[f32],
) -> Option<IntersectionId> {
    assert!(scores.len() >= 4, "four direction scores");
    super::encoding::min_direction(net, at, |d| {
        let o = scores[d.index()];
        let scale = if o.is_nan() {
            f64::INFINITY
        } else {
            (-f64::from(o)).exp()
        };
        dir_cost[d.index()] * scale
    })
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
            dec.begin_slot(&est);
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
            dec.begin_slot(&estimates(&net, &t));
            let at = IntersectionId::from_index(at);
            let next = dec.next_hop(&net, at, IntersectionId::from_index(dest), &o)
                .expect("every grid intersection has an out-link");
            prop_assert!(net.outgoing(at).iter().any(|&l| net.link(l).to == next));
        }
    }

    #[test]
    fn a_high_score_overrides_a_cheaper_direction_only_within_a_factor_e_squared() {
        let net = grid();
        let at = IntersectionId::from_index(12);
        let dest = IntersectionId::from_index(14);
        let mut dec = RouteDecoder::new(RouteDecoding::Residual);
        dec.begin_slot(&estimates(&net, &vec![10.0; net.num_links()]));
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
        for k in [RouteDecoding::Argmax, RouteDecoding::Residual] {
            assert_eq!(k.name().parse::<RouteDecoding>(), Ok(k));
        }
        let err = "dijkstra".parse::<RouteDecoding>().unwrap_err();
        assert!(err.contains("\"dijkstra\""), "{err}");
    }
}
