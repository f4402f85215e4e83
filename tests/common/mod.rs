//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod city;
pub mod db;
pub mod http;
pub mod nats;
pub mod pki;
pub mod rest;
pub mod results;
pub mod serve;
pub mod server;
pub mod sumo;
pub mod train;
pub mod vehicles;

/// Runs the `agdrp` binary the tests were built with; its whole output.
pub fn agdrp(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(args)
        .output()
        .expect("run agdrp")
}

/// One `per_seed` record of `agdrp evaluate --json` without what differs between two runs of
/// the same episode (the policy's name, wall-clock time): equal records are equal episodes.
pub fn episode_record(v: &serde_json::Value) -> serde_json::Map<String, serde_json::Value> {
    let mut r = v.as_object().expect("a per-seed record").clone();
    for k in ["policy", "wall_s", "steps_per_s"] {
        assert!(r.remove(k).is_some(), "per-seed record lacks {k}");
    }
    // Added after many records were committed: a new figure, not a changed one.
    r.remove("max_aoi_slots");
    assert!(r["mean_vehicle_travel_time_s"].is_number(), "{r:?}");
    r
}

/// The keys `agdrp simulate --json` and `agdrp evaluate --json` must both carry (issue #2's
/// JSON contract, which `evaluate` repeats averaged over seeds).
pub const JSON_CONTRACT_KEYS: [&str; 12] = [
    "vehicles",
    "arrived",
    "steps",
    "slot_ms",
    "mean_aoi_slots",
    "mean_aoi_ms",
    "aoi_bound_slots",
    "mean_road_travel_time_s",
    "mean_vehicle_travel_time_s",
    "mean_reward",
    "wall_s",
    "steps_per_s",
];
