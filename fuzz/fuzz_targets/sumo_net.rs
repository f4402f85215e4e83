//! Fuzz target `sumo_net`: arbitrary bytes as a SUMO network (`.net.xml` or gzip;
//! `agdrp::model::sumo_net::read_sumo_net`, docs/SUMO.md).
//! Invariants: nothing panics; an accepted net names only junctions it keeps, every road has
//! a positive finite length, free-flow time and capacity, every edge read is a link or counted
//! as left out, and it builds into a network (strongly connected) unless an edge id repeats.
#![no_main]

use agdrp::model::network_json::{build_network, NetworkDefaults};
use agdrp::model::sumo_net::read_sumo_net;
use libfuzzer_sys::fuzz_target;

const DEFAULTS: NetworkDefaults = NetworkDefaults {
    free_flow_mps: 13.9,
    capacity: 4.0,
};

fuzz_target!(|data: &[u8]| {
    let Ok(import) = read_sumo_net(data, 4.0) else {
        return;
    };
    let n = &import.network;
    for r in &n.roads {
        assert!(n.intersections.iter().any(|i| i.id == r.from));
        assert!(n.intersections.iter().any(|i| i.id == r.to));
        assert!(r.length_m.is_finite() && r.length_m > 0.0);
        assert!(r.free_flow_s.is_some_and(|t| t.is_finite() && t > 0.0));
        assert!(r.capacity.is_some_and(|c| c.is_finite() && c > 0.0));
    }
    // Every normal edge read is a link or counted as left out.
    let links: usize = n.roads.iter().map(|r| if r.oneway { 1 } else { 2 }).sum();
    let left_out = import.edges_not_for_cars + import.loops + import.edges_unreachable;
    assert_eq!(import.edges, links + left_out + import.edges_merged);
    assert_eq!(import.one_way_roads, n.roads.iter().filter(|r| r.oneway).count());
    assert_eq!(import.turns_banned, n.banned_turns.len());
    // The import keeps the largest part of the turn graph that is strongly connected, with no
    // loops or parallel links: only a duplicated edge id can make the network's rules (banned
    // turns included) refuse it.
    if let Err(e) = build_network(n, DEFAULTS) {
        let msg = e.to_string();
        assert!(msg.contains("duplicate road id"), "{msg}");
    }
});
