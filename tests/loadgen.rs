//! The load generator against the real server, in-process on port 0.
//!
//! Closed-loop check: on `tiny` with the scenario's seed and the analytic `aoi-aware` router
//! and `round-robin` scheduler, the fleet driven through the server's API must realise what
//! `agdrp simulate` realises for the same seed: every vehicle arrives, the mean vehicle
//! travel time within 5 % and the mean AoI within 15 % (or 0.1 slots). They are not identical
//! by construction: the server's round-robin has already turned for the slots before the
//! fleet attached, and its estimates are refreshed once per slot from the reports it has
//! received by then (docs/API.md, "Load generator").

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::{LoadgenConfig, LoadgenReport};
use agdrp::sim::runner::run_episode;
use agdrp::sim::Environment;
use common::server::Server;
use std::time::Duration;

async fn serve_and_load(edit: impl FnOnce(&mut LoadgenConfig)) -> LoadgenReport {
    let mut cfg = common::server::tiny();
    // 5 ms slots; a grant stays usable for 50 of them (0.25 s) on a loaded machine.
    cfg.time_scale = 20.0;
    let server = Server::start_with(cfg).await;
    let mut lg = LoadgenConfig::new(server.url(), load_scenario("tiny").unwrap());
    lg.duration = Some(Duration::from_secs(60));
    edit(&mut lg);
    let report = tokio::time::timeout(Duration::from_secs(90), agdrp::loadgen::run(lg))
        .await
        .expect("loadgen finished within 90 s")
        .unwrap();
    server.shutdown().await;
    report
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_through_the_server_realises_what_the_simulator_does() {
    let r = serve_and_load(|_| {}).await;
    let sc = load_scenario("tiny").unwrap();
    let mut env = Environment::new(sc.clone()).unwrap();
    let net = env.network().clone();
    let params = sc.policy.router_params();
    let mut policy =
        agdrp::policy::analytic("aoi-aware", "round-robin", &net, params, sc.seed).unwrap();
    let sim = run_episode(&mut env, &mut policy, sc.seed).unwrap().metrics;

    assert_eq!(r.arrived, sim.arrived, "{r:#?}");
    assert_eq!(r.arrived, 6);
    let tt = (r.mean_vehicle_travel_time_s - sim.mean_vehicle_travel_time_s).abs();
    assert!(
        tt <= 0.05 * sim.mean_vehicle_travel_time_s,
        "travel time {} vs simulate {}",
        r.mean_vehicle_travel_time_s,
        sim.mean_vehicle_travel_time_s
    );
    let aoi = (r.mean_aoi_slots - sim.mean_aoi_slots).abs();
    assert!(
        aoi <= (0.15 * sim.mean_aoi_slots).max(0.1),
        "AoI {} vs simulate {}",
        r.mean_aoi_slots,
        sim.mean_aoi_slots
    );
    assert_eq!(r.errors, 0, "{:?}", r.errors_by_status);
    assert!(r.reports_accepted > 0 && r.next_hop_requests >= 6);
    assert!(r.next_hop_p50_ms > 0.0 && r.next_hop_p99_ms >= r.next_hop_p50_ms);
    assert_eq!(r.decided_by.keys().collect::<Vec<_>>(), ["aoi-aware"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_open_loop_run_reports_with_unary_calls_and_times_them() {
    let r = serve_and_load(|lg| {
        lg.open_loop = true;
        lg.duration = Some(Duration::from_secs(2));
    })
    .await;
    let report = r.latency.get("report").expect("report latencies");
    assert_eq!(report.count, r.reports_accepted + r.reports_refused);
    assert!(r.reports_accepted > 0, "{r:#?}");
    let json = serde_json::to_value(&r).unwrap();
    for key in [
        "vehicles",
        "duration_s",
        "reports_accepted",
        "reports_refused",
        "reports_per_s",
        "next_hop_requests",
        "next_hop_p50_ms",
        "next_hop_p99_ms",
        "next_hop_p999_ms",
        "errors",
        "arrived",
        "mean_aoi_slots",
        "mean_vehicle_travel_time_s",
    ] {
        assert!(json.get(key).is_some(), "--json lacks {key}");
    }
}

#[tokio::test]
async fn a_server_that_is_not_there_is_a_clear_error() {
    let lg = LoadgenConfig::new("http://127.0.0.1:1", load_scenario("tiny").unwrap());
    let e = agdrp::loadgen::run(lg).await.unwrap_err().to_string();
    assert!(e.contains("cannot connect to http://127.0.0.1:1"), "{e}");
}
