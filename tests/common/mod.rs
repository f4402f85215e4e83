//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod db;
pub mod server;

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
