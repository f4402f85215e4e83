//! Fuzz target `sumo_trips`: arbitrary bytes as a SUMO trip file (`[demand] trips`;
//! `agdrp::sim::trips::read_sumo_trips`, docs/SUMO.md).
//! Invariants: nothing panics; accepted trips are non-empty, unique by id, with finite
//! departures ≥ 0 in order; tying them to a grid never panics and schedules each at the first
//! slot at or after its departure.
#![no_main]

use agdrp::model::{GridSpec, Network};
use agdrp::sim::trips::{read_sumo_trips, resolve};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(trips) = read_sumo_trips(data) else {
        return;
    };
    assert!(!trips.is_empty());
    let ids: std::collections::HashSet<&str> = trips.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(ids.len(), trips.len());
    for w in trips.windows(2) {
        assert!(w[0].depart_s <= w[1].depart_s);
    }
    for t in &trips {
        assert!(t.depart_s.is_finite() && t.depart_s >= 0.0);
    }
    let spec = GridSpec {
        rows: 2,
        cols: 3,
        ..GridSpec::default()
    };
    let net = Network::grid(spec).expect("grid");
    if let Ok(table) = resolve(&trips, &net, 0.1) {
        for s in table.schedule() {
            assert_ne!(s.origin, s.destination);
            let d = trips[s.index as usize].depart_s;
            assert!(s.slot as f64 * 0.1 >= d - 1e-6);
        }
    }
});
