//! A cell that dies (docs/CLUSTER.md "A cell that dies"): two real `agdrp serve --cell`
//! processes on a real `nats-server`, sharing one SQLite file, the load generator driving a
//! fleet over both; one cell is SIGKILLed mid-run. Its vehicles re-home to the other with
//! their sessions within the documented bound, nothing else stops, every vehicle arrives,
//! and the dead cell, started again, rebuilds from the buckets and the database.

mod common;

use common::city::{all_alive, cell_with, drive_targets, handovers, trips_and_segments};
use common::http::{get, get_json};
use common::nats::Nats;
use common::serve::sample;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// The liveness TTL the cells run with (`cell` in tests/common/city.rs: 2 s, 250 ms beats).
const TTL_S: f64 = 2.0;

/// Waits (bounded) until cell `c` serves at least `n` vehicles.
async fn serving_at_least(c: &common::serve::Serve, n: f64) {
    let end = Instant::now() + Duration::from_secs(60);
    while sample(
        &get(c.http, "/metrics").await.body,
        "agdrp_attached_vehicles",
    ) < n
    {
        assert!(Instant::now() < end, "cell never served {n} vehicles");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cell_killed_mid_run_has_its_vehicles_rehome_and_every_vehicle_arrives() {
    let nats = Nats::start();
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/city.db", dir.path().display());
    // Trip ends answered once committed: what the killed cell acknowledged is on disk, so
    // every arrival is in the database (PERSISTENCE.md; the default loses up to a batch).
    let commit = ["--durability", "commit"];
    let c0 = cell_with(&nats, 0, "1x2", &db, &commit);
    let c1 = cell_with(&nats, 1, "1x2", &db, &commit);
    all_alive(&[&c0, &c1]).await;
    let targets = vec![format!("http://{}", c0.grpc), format!("http://{}", c1.grpc)];
    let fleet = tokio::spawn(drive_targets(targets, "1x2", 40));
    // Mid-run: vehicles driving on both sides, some at intersections as it dies (they find
    // it gone at once and wait out the TTL), some mid-link (they find it later).
    serving_at_least(&c1, 8.0).await;
    tokio::time::sleep(Duration::from_secs(8)).await;
    let killed_at = Instant::now();
    c1.kill();
    let report = fleet.await.expect("the fleet task");
    eprintln!("{}", report.render());
    eprintln!(
        "killed {:.1} s before the end",
        killed_at.elapsed().as_secs_f64()
    );
    assert_eq!(report.arrived, 40, "{}", report.render());
    assert_eq!(
        report.server_arrived,
        40,
        "every trip ended at a cell: {}",
        report.render()
    );
    assert!(report.rehomed > 0, "nobody re-homed: {}", report.render());
    assert_eq!(report.rehome_failed, 0, "{}", report.render());
    // The bound: the TTL (the survivor must find the cell dead), one heartbeat, one retry.
    let took = report.latency["rehome"];
    assert!(
        took.max_ms <= (TTL_S + 0.25 + 1.0) * 1000.0,
        "re-homed within the bound: {took:?}"
    );
    let m0 = get(c0.http, "/metrics").await.body;
    assert_eq!(
        handovers(&m0, "in", "rehomed"),
        report.rehomed as f64,
        "every re-home was a take of the dead cell's session"
    );
    assert_eq!(
        sample(&m0, "agdrp_attached_vehicles"),
        0.0,
        "nobody left behind"
    );
    // One trip per vehicle, arrived; each re-homed one has the dead cell's segment.
    let (trips, segs) = trips_and_segments(&db).await;
    assert_eq!(trips.len(), 40, "{trips:?}");
    let mut per_vehicle: HashMap<&str, usize> = HashMap::new();
    for (v, _, _, outcome) in &trips {
        *per_vehicle.entry(v).or_default() += 1;
        assert_eq!(outcome, "arrived", "{v}");
    }
    assert!(per_vehicle.values().all(|&n| n == 1), "{per_vehicle:?}");
    let from_dead = segs.iter().filter(|s| s.1 == 1 && s.2 == 0).count() as u64;
    assert!(from_dead >= report.rehomed, "{segs:?}");
    // Started again, the dead cell rebuilds: alive to the other, the other's estimates read
    // from the bucket, no trip of its own left open.
    let c1 = cell_with(&nats, 1, "1x2", &db, &commit);
    all_alive(&[&c0, &c1]).await;
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        let v = get_json(c1.http, "/api/v1/cells").await;
        if !v["cells"][0]["estimate_lag_s"].is_null() {
            break;
        }
        assert!(
            Instant::now() < end,
            "no estimates of cell 0 at the restarted cell: {v}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let m1 = get(c1.http, "/metrics").await.body;
    assert_eq!(sample(&m1, "agdrp_attached_vehicles"), 0.0);
    c1.stop();
    c0.stop();
}
