//! Tests of banned turns: validation, and routing over links that honours them.

use super::*;
use crate::model::routing::{best_next_link, Dijkstra};
use proptest::prelude::*;

/// Grid intersection `r, c` of a `cols`-wide grid (row 0 south, ids row-major).
fn at(cols: usize, r: usize, c: usize) -> IntersectionId {
    IntersectionId::from_index(r * cols + c)
}

fn turn(from: IntersectionId, via: IntersectionId, to: IntersectionId) -> BannedTurn {
    BannedTurn { from, via, to }
}

fn grid(rows: usize, cols: usize) -> Network {
    Network::grid(GridSpec {
        rows,
        cols,
        ..GridSpec::default()
    })
    .unwrap()
}

#[test]
fn a_network_without_banned_turns_allows_every_turn_and_has_no_restrictions() {
    let net = grid(3, 3).with_banned_turns(&[]).unwrap();
    assert!(!net.has_turn_restrictions());
    assert!(net.banned_turns().is_empty());
    let came = net.link_between(at(3, 1, 0), at(3, 1, 1)).unwrap();
    assert_eq!(
        net.next_links(at(3, 1, 1), Some(came)),
        net.outgoing(at(3, 1, 1))
    );
}

#[test]
fn a_banned_turn_leaves_the_other_turns_and_a_vehicle_standing_there_free() {
    let c = 3;
    let (w, m, n) = (at(c, 1, 0), at(c, 1, 1), at(c, 2, 1));
    let net = grid(3, c).with_banned_turns(&[turn(w, m, n)]).unwrap();
    assert!(net.has_turn_restrictions());
    let came = net.link_between(w, m).unwrap();
    let north = net.link_between(m, n).unwrap();
    assert!(!net.turn_allowed(came, north));
    let allowed = net.next_links(m, Some(came));
    assert_eq!(allowed.len(), 3, "east, south and the U-turn");
    assert!(!allowed.contains(&north));
    assert!(
        net.next_links(m, None).contains(&north),
        "standing: any link"
    );
    assert_eq!(net.outgoing_allowed(m, Direction::North, Some(came)), None);
    assert_eq!(net.banned_turns(), [(came, north)]);
}

#[test]
fn banned_turns_that_name_no_link_or_strand_a_vehicle_are_refused_naming_them() {
    let c = 3;
    let e = grid(3, c)
        .with_banned_turns(&[turn(at(c, 0, 0), at(c, 1, 1), at(c, 2, 1))])
        .unwrap_err();
    assert!(matches!(e, NetworkError::UnknownTurn { .. }), "{e}");
    assert!(e.to_string().contains("there is no link"), "{e}");
    // Every turn out of 0,0 → 0,1 banned: east, north and back.
    let (a, b) = (at(c, 0, 0), at(c, 0, 1));
    let all: Vec<_> = [at(c, 0, 2), at(c, 1, 1), a]
        .into_iter()
        .map(|t| turn(a, b, t))
        .collect();
    let e = grid(3, c).with_banned_turns(&all).unwrap_err();
    assert!(matches!(e, NetworkError::TurnDeadEnd(_)), "{e}");
    // A 1×2 grid with its U-turns banned: A → B can go nowhere else.
    let (a, b) = (at(2, 0, 0), at(2, 0, 1));
    let e = grid(1, 2).with_banned_turns(&[turn(a, b, a)]).unwrap_err();
    assert!(matches!(e, NetworkError::TurnDeadEnd(_)), "{e}");
}

#[test]
fn a_ban_that_cuts_links_off_from_each_other_is_refused() {
    // A 1×3 line A - B - C: banning the way through B in both directions leaves each side its
    // U-turns, and nobody gets from A's side to C's.
    let (a, b, c) = (at(3, 0, 0), at(3, 0, 1), at(3, 0, 2));
    let e = grid(1, 3)
        .with_banned_turns(&[turn(a, b, c), turn(c, b, a)])
        .unwrap_err();
    assert!(matches!(e, NetworkError::TurnsStrand { .. }), "{e}");
}

/// The cost to `dest` from the end of each link by allowed turns, by Bellman–Ford.
fn brute_force(net: &Network, dest: IntersectionId, cost: &[f64]) -> Vec<f64> {
    let l = net.num_links();
    let mut h: Vec<f64> = (0..l)
        .map(|i| {
            if net.link(LinkId::from_index(i)).to == dest {
                0.0
            } else {
                f64::INFINITY
            }
        })
        .collect();
    for _ in 0..l {
        for i in 0..l {
            let li = LinkId::from_index(i);
            if net.link(li).to == dest {
                continue;
            }
            for &n in net.next_links(net.link(li).to, Some(li)) {
                h[i] = h[i].min(cost[n.index()] + h[n.index()]);
            }
        }
    }
    h
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn routing_with_banned_turns_finds_the_cheapest_allowed_path_and_follows_only_allowed_turns(
        bans in proptest::collection::vec((0usize..24, 0usize..4), 0..12),
        seed in any::<u64>(),
    ) {
        let base = grid(3, 3);
        // Each ban: a link and one of the turns out of it.
        let banned: Vec<BannedTurn> = bans
            .iter()
            .filter_map(|&(l, k)| {
                let link = base.link(LinkId::from_index(l));
                let out = base.outgoing(link.to);
                out.get(k % out.len()).map(|&n| turn(link.from, link.to, base.link(n).to))
            })
            .collect();
        let Ok(net) = base.with_banned_turns(&banned) else {
            return Ok(()); // refused: it strands someone (the test above checks the refusals)
        };
        let mut rng = crate::model::rng::Rng::new(seed, 0);
        let cost: Vec<f64> = (0..net.num_links()).map(|_| rng.uniform(1.0, 100.0)).collect();
        let mut d = Dijkstra::default();
        for dest in 0..net.num_intersections() {
            let dest = IntersectionId::from_index(dest);
            let want = brute_force(&net, dest, &cost);
            let to = d.to_dest(&net, dest, &cost);
            for (i, w) in want.iter().enumerate() {
                let got = to.rest_after(&net, LinkId::from_index(i));
                prop_assert!((got - w).abs() < 1e-9, "link {i}: {got} vs {w}");
                prop_assert!(got.is_finite(), "strongly connected by turns");
            }
            let node = to.node.to_vec();
            // Following the next hops from a standing start costs what the table says.
            for from in 0..net.num_intersections() {
                let from = IntersectionId::from_index(from);
                let (mut here, mut came, mut spent) = (from, None, 0.0);
                for _ in 0..net.num_links() * 4 {
                    if here == dest {
                        break;
                    }
                    let to = d.to_dest(&net, dest, &cost);
                    let l = best_next_link(&net, here, came, &cost, to).expect("a way on");
                    if let Some(c) = came {
                        prop_assert!(net.turn_allowed(c, l));
                    }
                    spent += cost[l.index()];
                    (here, came) = (net.link(l).to, Some(l));
                }
                prop_assert_eq!(here, dest);
                prop_assert!((spent - node[from.index()]).abs() < 1e-6, "{spent} vs {}", node[from.index()]);
            }
        }
    }
}
