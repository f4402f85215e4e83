//! Fuzz target `network_json`: arbitrary text as a road-network file
//! (`agdrp::model::network_json::parse_network_json`, docs/NETWORK_FORMAT.md).
//! Invariants: nothing panics; an accepted network satisfies the format's rules (positive,
//! finite lengths, times and capacities; every link's ends known; names resolve back).
#![no_main]

use agdrp::model::network_json::{parse_network_json, NetworkDefaults};
use libfuzzer_sys::fuzz_target;

const DEFAULTS: NetworkDefaults = NetworkDefaults {
    free_flow_mps: 13.9,
    capacity: 4.0,
};

fuzz_target!(|data: &[u8]| {
    let text = agdrp_fuzz::text(data);
    let Ok(net) = parse_network_json(&text, DEFAULTS) else {
        return;
    };
    assert!(net.num_intersections() > 0);
    for (i, m) in net.intersections().iter().enumerate() {
        assert_eq!(
            net.intersection_by_name(&m.name).map(|m| m.index()),
            Some(i)
        );
        assert!(m.x_m.is_finite() && m.y_m.is_finite());
    }
    for l in net.links() {
        assert!(l.length_m.is_finite() && l.length_m > 0.0);
        assert!(l.free_flow_s.is_finite() && l.free_flow_s > 0.0);
        assert!(l.capacity.is_finite() && l.capacity > 0.0);
        assert!(l.from.index() < net.num_intersections() && l.to.index() < net.num_intersections());
        assert_ne!(l.from, l.to);
    }
});
