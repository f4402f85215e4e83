//! Tests of the SUMO network import.

use super::*;

/// Three junctions in an L, two-way edges, one lane each but two on A-B, every turn but
/// the U-turns at B connected (the dead ends have their turnarounds, as netconvert builds them).
fn net(extra: &str, edges: &str) -> String {
    net_with(extra, edges, L_CONNECTIONS)
}
const L_CONNECTIONS: &str = r#"<connection from="AB" to="BC" fromLane="0" toLane="0"/>
  <connection from="CB" to="BA" fromLane="0" toLane="0"/>
  <connection from="BA" to="AB" fromLane="0" toLane="0"/>
  <connection from="BC" to="CB" fromLane="0" toLane="0"/>"#;

/// [`net`] with other connections.
fn net_with(extra: &str, edges: &str, connections: &str) -> String {
    format!(
        r#"<?xml version="1.0"?><net version="1.20">
  <edge id=":B_0" function="internal"><lane id=":B_0_0" index="0" speed="5" length="3"/></edge>
  {edges}
  <junction id="A" type="dead_end" x="0" y="0"/>
  <junction id="B" type="priority" x="100" y="0"/>
  <junction id="C" type="dead_end" x="100" y="200"/>
  <junction id=":B_0_0" type="internal" x="100" y="0"/>
  {connections}
  {extra}
</net>"#
    )
}
const EDGES: &str = r#"<edge id="AB" from="A" to="B"><lane id="AB_0" index="0" speed="10" length="100"/><lane id="AB_1" index="1" speed="12" length="100"/></edge>
  <edge id="BA" from="B" to="A"><lane id="BA_0" index="0" speed="10" length="100"/><lane id="BA_1" index="1" speed="10" length="100"/></edge>
  <edge id="BC" from="B" to="C"><lane id="BC_0" index="0" speed="10" length="200"/></edge>
  <edge id="CB" from="C" to="B"><lane id="CB_0" index="0" speed="10" length="200"/></edge>"#;

/// The ids of the junctions an import kept, in its order.
fn junction_ids(i: &SumoImport) -> Vec<&str> {
    i.network
        .intersections
        .iter()
        .map(|n| n.id.as_str())
        .collect()
}

#[test]
fn a_small_two_way_net_becomes_roads_with_lanes_speeds_and_lengths() {
    let i = read_sumo_net(net("", EDGES).as_bytes(), 4.0).unwrap();
    assert_eq!(i.edges, 4);
    let left_out = (
        i.edges_not_for_cars,
        i.edges_merged,
        i.loops,
        i.edges_unreachable,
    );
    assert_eq!(left_out, (0, 0, 0, 0), "nothing left out");
    let ids = junction_ids(&i);
    assert_eq!(ids, ["A", "B", "C"], "internal junctions dropped");
    assert_eq!(i.network.roads.len(), 2);
    let ab = &i.network.roads[0];
    assert_eq!(
        (ab.id.as_str(), ab.from.as_str(), ab.to.as_str()),
        ("AB", "A", "B")
    );
    assert_eq!(ab.capacity, Some(8.0), "two lanes × 4");
    // 100 m at the fastest lane's 12 m/s one way, 10 m/s back: the mean.
    assert!((ab.free_flow_s.unwrap() - (100.0 / 12.0 + 10.0) / 2.0).abs() < 1e-9);
    // Turns: at B, AB→BA and CB→BC (U-turns) have no connection, so they are banned.
    assert_eq!(i.turns_banned, 2);
    let banned: Vec<_> = i
        .network
        .banned_turns
        .iter()
        .map(|t| [t.from.as_str(), t.via.as_str(), t.to.as_str()])
        .collect();
    assert_eq!(banned, [["A", "B", "A"], ["C", "B", "C"]]);
    let d = super::super::network_json::NetworkDefaults {
        free_flow_mps: 13.9,
        capacity: 4.0,
    };
    let built = super::super::network_json::build_network(&i.network, d).unwrap();
    assert_eq!(built.num_links(), 4);
}

#[test]
fn a_gzipped_net_reads_the_same() {
    use std::io::Write;
    let text = net("", EDGES);
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(text.as_bytes()).unwrap();
    let gz = gz.finish().unwrap();
    assert_eq!(
        read_sumo_net(&gz, 4.0).unwrap(),
        read_sumo_net(text.as_bytes(), 4.0).unwrap()
    );
}

#[test]
fn bad_nets_are_refused_naming_the_element() {
    let zero = EDGES.replace(
        r#"speed="10" length="200"/></edge>
  <edge id="CB""#,
        r#"speed="10" length="0"/></edge>
  <edge id="CB""#,
    );
    let dangling = EDGES.replace(r#"from="C" to="B""#, r#"from="D" to="B""#);
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"not xml at all".to_vec(), "not XML"),
        (b"<html/>".to_vec(), "<html>"),
        (net("", "").into_bytes(), "no normal edges"),
        (net("", &zero).into_bytes(), "\"BC_0\""),
        (net("", &dangling).into_bytes(), "\"D\""),
        (
            net(r#"<connection from="AB" to="XY"/>"#, EDGES).into_bytes(),
            "\"XY\"",
        ),
        (
            // A → B does not meet C → B: no junction joins them.
            net(r#"<connection from="AB" to="CB"/>"#, EDGES).into_bytes(),
            "do not meet",
        ),
        (vec![0x1f, 0x8b, 0, 1, 2], "gzip"),
    ];
    for (bytes, needle) in cases {
        let e = read_sumo_net(&bytes, 4.0).unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    }
}

/// One lane `id_0` of `len` m at 10 m/s, cars allowed unless `lane_attrs` says otherwise.
fn edge(id: &str, from: &str, to: &str, len: f64, lane_attrs: &str) -> String {
    format!(
        r#"<edge id="{id}" from="{from}" to="{to}"><lane id="{id}_0" index="0" speed="10" length="{len}" {lane_attrs}/></edge>"#
    )
}

fn built(i: &SumoImport) -> crate::model::Network {
    let d = super::super::network_json::NetworkDefaults {
        free_flow_mps: 13.9,
        capacity: 4.0,
    };
    super::super::network_json::build_network(&i.network, d).unwrap()
}

#[test]
fn one_way_edges_become_one_way_roads() {
    // A one-way ring A → B → C → A.
    let edges = [
        edge("AB", "A", "B", 100.0, ""),
        edge("BC", "B", "C", 200.0, ""),
        edge("CA", "C", "A", 220.0, ""),
    ]
    .join("\n");
    let ring = r#"<connection from="AB" to="BC"/><connection from="BC" to="CA"/>
        <connection from="CA" to="AB"/>"#;
    let text = net_with("", &edges, ring);
    let i = read_sumo_net(text.as_bytes(), 4.0).unwrap();
    assert_eq!(i.one_way_roads, 3);
    assert_eq!(i.edges_unreachable, 0);
    assert!(i.network.roads.iter().all(|r| r.oneway));
    let n = built(&i);
    assert_eq!((n.num_roads(), n.num_links()), (3, 3));
    assert!((n.links()[2].length_m - 220.0).abs() < 1e-9);
}

#[test]
fn edges_cars_may_not_use_are_left_out_and_lanes_count_only_for_cars() {
    let edges = [
        EDGES.to_owned(),
        // A footpath and a rail line B-C-B beside the road.
        edge("Fp", "B", "C", 150.0, r#"allow="pedestrian""#),
        edge("Fp2", "C", "B", 150.0, r#"disallow="all""#),
    ]
    .join("\n");
    let i = read_sumo_net(net("", &edges).as_bytes(), 4.0).unwrap();
    assert_eq!((i.edges, i.edges_not_for_cars), (6, 2));
    assert_eq!(i.network.roads.len(), 2);
    // A lane for buses only does not count toward the road's capacity.
    let bus = EDGES.replace(
        r#"<lane id="AB_1" index="1" speed="12" length="100"/>"#,
        r#"<lane id="AB_1" index="1" speed="12" length="100" allow="bus"/>"#,
    );
    let i = read_sumo_net(net("", &bus).as_bytes(), 4.0).unwrap();
    let ab = &i.network.roads[0];
    assert_eq!(ab.capacity, Some(6.0), "(1 + 2 lanes) / 2 × 4");
    assert!(
        (ab.free_flow_s.unwrap() - 10.0).abs() < 1e-9,
        "the bus lane's 12 m/s is not the road's"
    );
}

#[test]
fn parallel_edges_merge_into_one_link_with_both_edges_lanes() {
    let edges = [EDGES.to_owned(), edge("AB2", "A", "B", 50.0, "")].join("\n");
    let i = read_sumo_net(net("", &edges).as_bytes(), 4.0).unwrap();
    assert_eq!(i.edges_merged, 1);
    let ab = &i.network.roads[0];
    assert_eq!(ab.id, "AB");
    // A → B: the faster edge's 50 m at 10 m/s, lanes 2 + 1; back: 100 m, 2 lanes.
    assert!((ab.length_m - 75.0).abs() < 1e-9, "{}", ab.length_m);
    assert_eq!(ab.capacity, Some(4.0 * 2.5));
}

#[test]
fn only_the_largest_strongly_connected_part_is_kept() {
    // The two-way L plus a one-way stub C → D into a dead end, and a loop at A.
    let edges = [
        EDGES.to_owned(),
        edge("CD", "C", "D", 50.0, ""),
        edge("AA", "A", "A", 30.0, ""),
    ]
    .join("\n");
    let extra = r#"<junction id="D" type="dead_end" x="100" y="250"/>"#;
    let i = read_sumo_net(net(extra, &edges).as_bytes(), 4.0).unwrap();
    assert_eq!(
        (i.edges_unreachable, i.junctions_unreachable, i.loops),
        (1, 1, 1)
    );
    let ids = junction_ids(&i);
    assert_eq!(ids, ["A", "B", "C"]);
    assert_eq!(built(&i).num_links(), 4);
}

#[test]
fn a_dead_end_without_a_turnaround_is_left_out_with_the_road_into_it() {
    // The L without the turnaround at C, and with the U-turn at B: whoever drove B → C could
    // not go on, so B-C goes; A-B stays, its U-turn at B allowed and at A too.
    let turns = L_CONNECTIONS.replace(
        r#"<connection from="BC" to="CB" fromLane="0" toLane="0"/>"#,
        r#"<connection from="AB" to="BA" fromLane="0" toLane="0"/>"#,
    );
    let i = read_sumo_net(net_with("", EDGES, &turns).as_bytes(), 4.0).unwrap();
    assert_eq!((i.edges_unreachable, i.junctions_unreachable), (2, 1));
    assert_eq!(junction_ids(&i), ["A", "B"]);
    assert_eq!(i.turns_banned, 0, "both U-turns are connected");
    assert_eq!(built(&i).num_links(), 2);
}

#[test]
fn a_turn_only_a_bus_lane_connects_is_banned_for_cars() {
    // B → C gets a second lane for buses; the turn A-B → B-C is connected only into it.
    let edges = EDGES.replace(
        r#"<lane id="BC_0" index="0" speed="10" length="200"/>"#,
        r#"<lane id="BC_0" index="0" speed="10" length="200"/><lane id="BC_1" index="1" speed="10" length="200" allow="bus"/>"#,
    );
    let turns = L_CONNECTIONS
        .replace(
            r#"<connection from="AB" to="BC" fromLane="0" toLane="0"/>"#,
            r#"<connection from="AB" to="BC" fromLane="0" toLane="1"/>"#,
        )
        // Keep the rest connected: U-turns at B.
        .to_owned()
        + r#"<connection from="AB" to="BA" fromLane="0" toLane="0"/><connection from="CB" to="BC" fromLane="0" toLane="0"/>"#;
    let i = read_sumo_net(net_with("", &edges, &turns).as_bytes(), 4.0).unwrap();
    assert_eq!(
        i.edges_unreachable, 2,
        "B-C cannot be entered by car from A-B: {i:?}"
    );
}

proptest::proptest! {
    /// Any bytes, and any damage to a real net: a network or an error, never a panic.
    #[test]
    fn any_bytes_read_as_a_network_or_an_error(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..400)) {
        let _ = read_sumo_net(&bytes, 4.0);
    }

    #[test]
    fn a_damaged_net_reads_or_is_refused(cut in 0usize..2000, junk in "[<>\"=a-z0-9 /]{0,12}") {
        let text = net("", EDGES);
        let cut = cut.min(text.len());
        let mut damaged = text.as_bytes()[..cut].to_vec();
        damaged.extend_from_slice(junk.as_bytes());
        damaged.extend_from_slice(&text.as_bytes()[cut..]);
        if let Ok(i) = read_sumo_net(&damaged, 4.0) {
            let d = super::super::network_json::NetworkDefaults { free_flow_mps: 13.9, capacity: 4.0 };
            let _ = super::super::network_json::build_network(&i.network, d);
        }
    }
}
