//! Tests of the road network: building, validation, directions.

use super::*;

#[test]
fn the_default_grid_has_16_intersections_24_roads_and_48_links() {
    let net = Network::grid(GridSpec::default()).unwrap();
    assert_eq!(net.num_intersections(), 16);
    assert_eq!(net.num_roads(), 24);
    assert_eq!(net.num_links(), 48);
    let ft: Vec<f64> = net.links().iter().map(|l| l.free_flow_s.round()).collect();
    assert!(ft.iter().all(|&t| t == 18.0 || t == 31.0), "{ft:?}");
    assert_eq!(ft.iter().filter(|&&t| t == 31.0).count(), 24);
}

#[test]
fn grid_links_point_the_right_way_and_reverse_pairs_match() {
    let net = Network::grid(GridSpec::default()).unwrap();
    let corner = IntersectionId(0);
    assert_eq!(net.outgoing(corner).len(), 2);
    let east = net.outgoing_in(corner, Direction::East).unwrap();
    assert_eq!(net.link(east).to, IntersectionId(1));
    let north = net.outgoing_in(corner, Direction::North).unwrap();
    assert_eq!(net.link(north).to, IntersectionId(4));
    for (i, l) in net.links().iter().enumerate() {
        let id = LinkId::from_index(i);
        let rev = net.link(net.reverse(id).unwrap());
        assert_eq!(net.road_of(id), net.road_of(net.reverse(id).unwrap()));
        assert_eq!(
            net.road_links(net.road_of(id))[i % 2],
            id,
            "road r owns 2r and 2r + 1"
        );
        assert_eq!((l.from, l.to), (rev.to, rev.from));
    }
}

fn node(name: &str, x: f64, y: f64) -> Intersection {
    Intersection {
        name: name.into(),
        x_m: x,
        y_m: y,
    }
}
fn road(name: &str, a: u32, b: u32, len: f64) -> RoadSpec {
    RoadSpec {
        name: name.into(),
        a: IntersectionId(a),
        b: IntersectionId(b),
        length_m: len,
        free_flow_s: len / 13.9,
        capacity: 4.0,
        oneway: false,
    }
}

#[test]
fn a_disconnected_network_names_the_unreachable_intersection() {
    let err = Network::new(
        vec![
            node("a", 0.0, 0.0),
            node("b", 1.0, 0.0),
            node("c", 5.0, 5.0),
        ],
        vec![road("ab", 0, 1, 100.0)],
    )
    .unwrap_err();
    assert_eq!(err, NetworkError::Disconnected("c".into(), "a".into()));
}

#[test]
fn bad_roads_are_rejected_by_name() {
    let nodes = || vec![node("a", 0.0, 0.0), node("b", 1.0, 0.0)];
    let e = Network::new(nodes(), vec![road("ab", 0, 1, -3.0)]).unwrap_err();
    assert!(e.to_string().contains("\"ab\"") && e.to_string().contains("length_m"));
    let e = Network::new(nodes(), vec![road("ab", 0, 1, 1.0), road("ab", 1, 0, 1.0)]);
    assert_eq!(e.unwrap_err(), NetworkError::DuplicateRoad("ab".into()));
    let e = Network::new(nodes(), vec![road("aa", 0, 0, 1.0)]).unwrap_err();
    assert_eq!(e, NetworkError::SelfLoop("aa".into()));
    let e = Network::new(vec![node("a", 0.0, 0.0), node("a", 1.0, 0.0)], vec![]);
    assert_eq!(
        e.unwrap_err(),
        NetworkError::DuplicateIntersection("a".into())
    );
}

#[test]
fn two_roads_in_one_compass_direction_build_but_have_no_compass_table() {
    let net = Network::new(
        vec![
            node("a", 0.0, 0.0),
            node("b", 10.0, 1.0),
            node("c", 10.0, -1.0),
        ],
        vec![road("ab", 0, 1, 10.0), road("ac", 0, 2, 10.0)],
    )
    .unwrap();
    let e = net.compass().unwrap_err();
    assert!(matches!(e, NetworkError::DirectionClash { .. }), "{e}");
    assert!(e.to_string().contains("\"a\""), "{e}");
}

fn one_way(name: &str, a: u32, b: u32, len: f64) -> RoadSpec {
    RoadSpec {
        oneway: true,
        ..road(name, a, b, len)
    }
}

#[test]
fn a_one_way_ring_has_one_link_per_road_and_no_reverse() {
    let nodes = vec![
        node("a", 0.0, 0.0),
        node("b", 100.0, 0.0),
        node("c", 100.0, 100.0),
    ];
    let net = Network::new(
        nodes,
        vec![
            one_way("ab", 0, 1, 100.0),
            road("bc", 1, 2, 100.0),
            one_way("ca", 2, 0, 141.0),
        ],
    )
    .unwrap();
    assert_eq!((net.num_roads(), net.num_links()), (3, 4));
    let ab = net.road_links(RoadId(0));
    assert_eq!(ab.len(), 1);
    assert_eq!(net.reverse(ab[0]), None);
    let bc = net.road_links(RoadId(1));
    assert_eq!(bc, [LinkId(1), LinkId(2)]);
    assert_eq!(net.reverse(bc[0]), Some(bc[1]));
    assert_eq!(net.road_of(LinkId(3)), RoadId(2));
    // a: out only to b, in only from c.
    assert_eq!(net.outgoing(IntersectionId(0)), [LinkId(0)]);
    assert_eq!(net.incoming(IntersectionId(0)), [LinkId(3)]);
    assert_eq!(net.link(LinkId(3)).heading_deg.round(), 225.0);
}

#[test]
fn a_one_way_road_into_a_dead_end_is_refused_naming_it() {
    let nodes = vec![
        node("a", 0.0, 0.0),
        node("b", 100.0, 0.0),
        node("c", 200.0, 0.0),
    ];
    let e = Network::new(
        nodes,
        vec![road("ab", 0, 1, 100.0), one_way("bc", 1, 2, 100.0)],
    )
    .unwrap_err();
    assert_eq!(e, NetworkError::NoWayBack("c".into(), "a".into()));
    assert!(e.to_string().contains("no way back"), "{e}");
}

#[test]
fn a_one_way_and_a_two_way_road_over_one_pair_are_parallel() {
    let nodes = || vec![node("a", 0.0, 0.0), node("b", 100.0, 0.0)];
    let e = Network::new(
        nodes(),
        vec![road("ab", 0, 1, 100.0), one_way("ba", 1, 0, 100.0)],
    )
    .unwrap_err();
    assert!(matches!(e, NetworkError::ParallelRoads(..)), "{e}");
    // Two one-way roads, one each way, are a two-way street in all but name.
    let net = Network::new(
        nodes(),
        vec![one_way("ab", 0, 1, 100.0), one_way("ba", 1, 0, 90.0)],
    )
    .unwrap();
    assert_eq!(net.num_links(), 2);
    assert_eq!(net.reverse(LinkId(0)), None, "separate roads");
}

/// A star: the centre joined to six arms at 60° apart (a SUMO spider's inner ring).
fn star() -> Network {
    let mut nodes = vec![node("hub", 0.0, 0.0)];
    let mut roads = Vec::new();
    for k in 0..6u32 {
        let a = (k as f64 * 60.0 + 10.0).to_radians();
        nodes.push(node(&format!("arm{k}"), 100.0 * a.sin(), 100.0 * a.cos()));
        roads.push(road(&format!("r{k}"), 0, k + 1, 100.0));
    }
    Network::new(nodes, roads).unwrap()
}

#[test]
fn a_junction_may_have_any_number_of_roads_and_then_has_no_compass_table() {
    let net = star();
    let hub = IntersectionId(0);
    assert_eq!(net.outgoing(hub).len(), 6);
    let e = net.compass().unwrap_err();
    assert!(
        matches!(e, NetworkError::DirectionClash { intersection, .. } if intersection == "hub"),
        "{e}"
    );
    assert_eq!(net.outgoing_in(hub, Direction::North), None, "no table");
    // Outgoing links go by compass direction, then heading.
    let headings: Vec<f64> = net
        .outgoing(hub)
        .iter()
        .map(|&l| net.link(l).heading_deg.round())
        .collect();
    assert_eq!(headings, [10.0, 70.0, 130.0, 190.0, 250.0, 310.0]);
    // Shortest paths do not need the table.
    let mut d = crate::model::routing::Dijkstra::default();
    let ft: Vec<f64> = net.links().iter().map(|l| l.free_flow_s).collect();
    let to = d.costs_to(&net, IntersectionId(3), &ft);
    assert!((to[1] - 200.0 / 13.9).abs() < 1e-9, "{}", to[1]);
}

#[test]
fn the_grid_has_a_compass_table_holding_each_outgoing_link_under_its_direction() {
    let net = Network::grid(GridSpec::default()).unwrap();
    let t = net.compass().unwrap();
    assert_eq!(t.len(), 16);
    for (m, dirs) in t.iter().enumerate() {
        let held: Vec<LinkId> = dirs.iter().flatten().copied().collect();
        assert_eq!(
            held,
            net.outgoing(IntersectionId::from_index(m)),
            "N, E, S, W order"
        );
        for (d, l) in Direction::ALL.iter().zip(dirs) {
            if let Some(l) = l {
                assert_eq!(net.link(*l).direction, *d);
                assert_eq!(net.link(*l).from.index(), m);
            }
        }
    }
}
