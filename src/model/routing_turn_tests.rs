//! Tests of the turn penalty (`routing::TurnPenalty`): how turns are counted, that a penalty
//! straightens a route among equally short ones, and that the costs it plans with are the
//! costs a vehicle following its hops pays.

use super::*;
use crate::model::network::{BannedTurn, GridSpec};
use proptest::prelude::*;

/// Grid intersection `r, c` of a `cols`-wide grid (row 0 south, ids row-major).
fn at(cols: usize, r: usize, c: usize) -> IntersectionId {
    IntersectionId::from_index(r * cols + c)
}

fn grid(rows: usize, cols: usize, square: bool) -> Network {
    let g = GridSpec::default();
    Network::grid(GridSpec {
        rows,
        cols,
        // Square blocks: every monotone path across the grid is equally short.
        block_y_m: if square { g.block_x_m } else { g.block_y_m },
        ..g
    })
    .unwrap()
}

/// The hops from `from` to `to` following `best_next_link` under `cost` and `penalty`:
/// (links driven, what they cost with their turns' penalties).
fn drive(
    net: &Network,
    from: IntersectionId,
    to: IntersectionId,
    cost: &[f64],
    penalty: TurnPenalty,
) -> (Vec<LinkId>, f64) {
    let mut d = Dijkstra::with_penalty(penalty);
    let (mut here, mut came, mut links, mut paid) = (from, None, Vec::new(), 0.0);
    while here != to {
        let dest = d.to_dest(net, to, cost);
        let l = best_next_link(net, here, came, cost, dest).expect("a way on");
        paid += cost[l.index()] + penalty.of(net, came, l);
        links.push(l);
        assert!(links.len() <= 4 * net.num_links(), "no arrival");
        (here, came) = (net.link(l).to, Some(l));
    }
    (links, paid)
}

fn turns(net: &Network, route: &[LinkId]) -> u32 {
    route
        .windows(2)
        .map(|w| turns_between(net, w[0], w[1]))
        .sum()
}

#[test]
fn turns_are_counted_by_heading_change_and_a_u_turn_counts_two() {
    let net = grid(3, 3, false);
    let c = 3;
    let link = |a, b| net.link_between(a, b).unwrap();
    let (w, m, e, n) = (at(c, 1, 0), at(c, 1, 1), at(c, 1, 2), at(c, 2, 1));
    assert_eq!(
        turns_between(&net, link(w, m), link(m, e)),
        0,
        "straight on"
    );
    assert_eq!(turns_between(&net, link(w, m), link(m, n)), 1, "left");
    assert_eq!(turns_between(&net, link(w, m), link(m, w)), 2, "back");
    let p = TurnPenalty(3.0);
    assert_eq!(p.of(&net, Some(link(w, m)), link(m, w)), 6.0);
    assert_eq!(p.of(&net, None, link(m, w)), 0.0, "standing, nothing turns");
    assert_eq!(
        TurnPenalty::default().of(&net, Some(link(w, m)), link(m, n)),
        0.0
    );
}

/// Square blocks whose lengths differ by millimetres (as a SUMO grid's do, by junction
/// geometry): free-flow routing follows the millimetres and zigzags, a 2 s turn penalty
/// crosses with one turn over a path as short to the centimetre.
#[test]
fn a_turn_penalty_picks_the_straightest_of_nearly_equal_paths() {
    let net = grid(5, 5, true);
    let (from, to) = (at(5, 0, 0), at(5, 4, 4));
    let mut zigzags = 0;
    for seed in 1..=8 {
        let mut rng = crate::model::rng::Rng::new(seed, 0);
        let cost: Vec<f64> = net
            .links()
            .iter()
            .map(|l| l.free_flow_s + rng.uniform(0.0, 1e-3))
            .collect();
        let (plain, plain_cost) = drive(&net, from, to, &cost, TurnPenalty::default());
        let (straight, _) = drive(&net, from, to, &cost, TurnPenalty(2.0));
        let length = |r: &[LinkId]| r.iter().map(|l| cost[l.index()]).sum::<f64>();
        assert!(
            length(&straight) < plain_cost + 0.01,
            "seed {seed}: as short"
        );
        assert_eq!(turns(&net, &straight), 1, "seed {seed}: one turn across");
        zigzags += usize::from(turns(&net, &plain) > 1);
    }
    assert!(
        zigzags > 0,
        "free-flow routing never zigzagged: the test shows nothing"
    );
}

#[test]
fn a_route_with_a_penalty_still_honours_banned_turns() {
    let c = 3;
    let (w, m, n) = (at(c, 1, 0), at(c, 1, 1), at(c, 2, 1));
    let net = grid(3, 3, false)
        .with_banned_turns(&[BannedTurn {
            from: w,
            via: m,
            to: n,
        }])
        .unwrap();
    // w → m → n a second cheaper than the other two-block way, so only the ban keeps a route
    // off it.
    let mut cost: Vec<f64> = net.links().iter().map(|l| l.free_flow_s).collect();
    for (a, b) in [(w, m), (m, n)] {
        cost[net.link_between(a, b).unwrap().index()] -= 0.5;
    }
    let (route, _) = drive(&net, w, n, &cost, TurnPenalty(5.0));
    assert!(
        route.windows(2).all(|p| net.turn_allowed(p[0], p[1])),
        "{route:?}"
    );
}

proptest! {
    /// Bellman consistency: a vehicle that follows the hops pays exactly the cost to go the
    /// planner gave its start, turns included, and never less than the shortest path.
    #[test]
    fn following_the_hops_pays_the_planned_cost_to_go(
        rows in 2usize..5, cols in 2usize..5, seed in any::<u64>(), p in 0.0f64..60.0,
    ) {
        let net = grid(rows, cols, false);
        let mut rng = crate::model::rng::Rng::new(seed, 0);
        let cost: Vec<f64> = (0..net.num_links()).map(|_| rng.uniform(1.0, 100.0)).collect();
        let m = net.num_intersections();
        let (from, to) = (IntersectionId::from_index(0), IntersectionId::from_index(m - 1));
        let planned = Dijkstra::with_penalty(TurnPenalty(p)).to_dest(&net, to, &cost).node[0];
        let shortest = Dijkstra::default().to_dest(&net, to, &cost).node[0];
        let (_, paid) = drive(&net, from, to, &cost, TurnPenalty(p));
        prop_assert!((paid - planned).abs() < 1e-6, "{paid} vs {planned}");
        prop_assert!(planned + 1e-9 >= shortest);
    }
}
