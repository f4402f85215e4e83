//! The server's database, end to end: a loadgen run on `tiny` against the real server writes
//! the trips, decisions and policy version it should, on SQLite and on PostgreSQL; a restart
//! keeps them (and serves them over REST); a graceful shutdown under load loses nothing the
//! server accepted; a database path that cannot be used is a clear start-up error.

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::LoadgenConfig;
use agdrp::server::{Listeners, ServerConfig};
use agdrp::store::{DecisionQuery, Store, TripOutcome, TripQuery};
use common::db::{on_postgres, on_sqlite};
use common::http::get_json;
use common::server::Server;
use std::time::Duration;

fn config(db: &str, scenario: &str) -> ServerConfig {
    let mut cfg = common::server::tiny();
    cfg.scenario = load_scenario(scenario).unwrap();
    cfg.time_scale = 20.0;
    cfg.shutdown_grace = Duration::from_secs(2);
    cfg.database = Some(db.into());
    cfg.snapshot_interval = Duration::from_millis(200);
    // Some tests drive more vehicles than the scenario's fleet from one load generator.
    cfg.limits.max_vehicles = Some(1000);
    cfg.limits.max_vehicles_per_peer = Some(1000);
    cfg
}

/// A server on `cfg`, once its database is open and HTTP answers.
async fn start(cfg: ServerConfig) -> Server {
    let server = Server::start_with(cfg).await;
    for _ in 0..400 {
        if server.cell.is_persisted() && std::net::TcpStream::connect(server.http).is_ok() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    server
}

async fn a_loadgen_run_writes_its_trips_and_decisions_and_a_restart_keeps_them(url: String) {
    let server = start(config(&url, "tiny")).await;
    let mut lg = LoadgenConfig::new(
        format!("http://{}", server.grpc),
        load_scenario("tiny").unwrap(),
    );
    lg.id_prefix = "car".into();
    lg.duration = Some(Duration::from_secs(60));
    let report = agdrp::loadgen::run(lg).await.unwrap();
    assert_eq!(report.arrived, 6, "{report:#?}");
    let made = server.cell.metrics().next_hops_total();
    server.shutdown().await;

    let store = Store::open(&url).await.unwrap();
    let trips = store
        .trips(&TripQuery {
            page_size: 100,
            ..TripQuery::default()
        })
        .await
        .unwrap();
    assert_eq!(trips.items.len(), 6, "{trips:#?}");
    for t in &trips.items {
        assert_eq!(t.outcome, Some(TripOutcome::Arrived), "{t:?}");
        let tt = t.travel_time_s.expect("an arrived trip has a travel time");
        assert!(tt > 0.0 && tt < 600.0, "{t:?}");
        assert!(t.hops >= 1, "{t:?}");
    }
    let mean: f64 = trips
        .items
        .iter()
        .filter_map(|t| t.travel_time_s)
        .sum::<f64>()
        / trips.items.len() as f64;
    // The server counts from the attach slot, the fleet from its first move: within a second.
    assert!(
        (mean - report.mean_vehicle_travel_time_s).abs() < 1.0,
        "server {mean} vs loadgen {}",
        report.mean_vehicle_travel_time_s
    );
    let decisions = store
        .decisions(&DecisionQuery {
            page_size: 1000,
            ..DecisionQuery::default()
        })
        .await
        .unwrap();
    assert_eq!(decisions.items.len() as u64, made);
    assert_eq!(decisions.items.len() as u64, report.next_hop_requests);
    let car0 = store
        .decisions(&DecisionQuery {
            vehicle_id: Some("car-0".into()),
            page_size: 1000,
            ..DecisionQuery::default()
        })
        .await
        .unwrap();
    assert!(!car0.items.is_empty());
    assert!(car0.items.iter().all(|d| d.vehicle_id == "car-0"));
    let policies = store.policy_versions().await.unwrap();
    assert_eq!(policies.len(), 1);
    assert_eq!(policies[0].name, "aoi-aware");
    assert!(policies[0].unloaded_at_ms.is_some(), "unloaded at shutdown");
    assert!(!store.latest_road_snapshot().await.unwrap().is_empty());
    store.close().await;

    // A restart keeps them, and serves them.
    let server = start(config(&url, "tiny")).await;
    let page = get_json(server.http, "/api/v1/trips?vehicle_id=car-3").await;
    let items = page["trips"].as_array().unwrap();
    assert_eq!(items.len(), 1, "{page}");
    assert_eq!(items[0]["outcome"], "arrived");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_sqlite_a_loadgen_run_writes_its_trips_and_decisions_and_a_restart_keeps_them() {
    on_sqlite(a_loadgen_run_writes_its_trips_and_decisions_and_a_restart_keeps_them).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_postgres_a_loadgen_run_writes_its_trips_and_decisions_and_a_restart_keeps_them() {
    on_postgres(a_loadgen_run_writes_its_trips_and_decisions_and_a_restart_keeps_them).await;
}

async fn a_shutdown_under_load_loses_nothing_accepted(url: String) {
    shutdown_under_load(url, true).await;
}

async fn a_shutdown_under_load_without_resume_ends_every_trip(url: String) {
    shutdown_under_load(url, false).await;
}

/// With resume (the default) the live trips stay open, resumable, for the next run; without,
/// the shutdown ends them.
async fn shutdown_under_load(url: String, resume: bool) {
    let mut cfg = config(&url, "paper");
    if !resume {
        cfg.durability.resume_window = Duration::ZERO;
    }
    let server = start(cfg).await;
    let target = server.url();
    let fleet = tokio::spawn(async move {
        let mut lg = LoadgenConfig::new(target, load_scenario("paper").unwrap());
        lg.vehicles = Some(200);
        lg.detach_at_end = false;
        agdrp::loadgen::run(lg).await
    });
    // Let the fleet attach and drive a while, then pull the plug mid-run.
    for _ in 0..400 {
        if server.cell.metrics().next_hops_total() > 250 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let cell = server.cell.clone();
    server.shutdown().await;
    let _ = fleet.await; // the fleet sees the server go away: an error is expected
    let made = cell.metrics().next_hops_total();
    assert!(made > 250);

    let store = Store::open(&url).await.unwrap();
    let counts = store.counts().await.unwrap();
    assert_eq!(
        counts.decisions, made,
        "every decision made is stored: {counts:?}"
    );
    assert_eq!(counts.trips, 200, "{counts:?}");
    if resume {
        let live = cell.attached() as u64;
        assert!(live > 0, "vehicles were driving at the shutdown");
        assert_eq!(
            counts.open_trips, live,
            "the live trips stay open: {counts:?}"
        );
        let resumable = store.open_trips().await.unwrap();
        assert_eq!(resumable.len() as u64, live, "each kept its token's digest");
        assert!(resumable.iter().all(|t| t.token_sha256.len() == 64));
    } else {
        assert_eq!(
            counts.open_trips, 0,
            "every open trip was ended at shutdown"
        );
    }
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_sqlite_a_shutdown_under_load_without_resume_ends_every_trip() {
    on_sqlite(a_shutdown_under_load_without_resume_ends_every_trip).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_sqlite_a_shutdown_under_load_loses_nothing_accepted() {
    on_sqlite(a_shutdown_under_load_loses_nothing_accepted).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_postgres_a_shutdown_under_load_loses_nothing_accepted() {
    on_postgres(a_shutdown_under_load_loses_nothing_accepted).await;
}

#[tokio::test]
async fn a_missing_or_read_only_database_path_is_a_clear_start_up_error() {
    let dir = tempfile::tempdir().unwrap();
    let missing = format!("sqlite://{}/no/such/dir/agdrp.db", dir.path().display());
    let ro = dir.path().join("ro.db");
    std::fs::write(&ro, b"").unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&ro, perm).unwrap();
    let read_only = format!("sqlite://{}", ro.display());
    for (url, want) in [(missing, "does not exist"), (read_only, "read-only")] {
        let any = "127.0.0.1:0".parse().unwrap();
        let listeners = Listeners::bind(any).await.unwrap();
        let e = agdrp::server::run(config(&url, "tiny"), listeners, std::future::pending())
            .await
            .unwrap_err()
            .to_string();
        assert!(e.contains("database") && e.contains(want), "{url}: {e}");
    }
}
