//! Vehicles handed over between the cells of a city (docs/CLUSTER.md "Handover"): two real
//! `agdrp serve --cell` processes on a real `nats-server`, sharing one database, and the load
//! generator driving a fleet across the border between them, following the redirects.

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::{city::City, LoadgenConfig, LoadgenReport};
use agdrp::model::cells::CellPlan;
use common::http::{get, get_json};
use common::nats::Nats;
use common::serve::{sample, Serve, OPEN_LIMITS};
use sqlx::Connection;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Cell `id` of `paper` in `plan` cells on `nats`, writing to `db`.
fn cell(nats: &Nats, id: u32, plan: &str, db: &str) -> Serve {
    let (id, url) = (id.to_string(), nats.url());
    let mut args = vec![
        "--scenario",
        "paper",
        "--cell",
        &id,
        "--nats",
        &url,
        "--cells",
        plan,
        "--cell-ttl-s",
        "2",
        "--cell-heartbeat-ms",
        "250",
        "--database",
        db,
    ];
    args.extend(OPEN_LIMITS);
    Serve::start(None, &args)
}

/// Waits until every cell sees every other alive.
async fn all_alive(cells: &[&Serve]) {
    let end = Instant::now() + Duration::from_secs(10);
    'again: while Instant::now() < end {
        for c in cells {
            let v = get_json(c.http, "/api/v1/cells").await;
            let alive = v["cells"].as_array().unwrap().iter();
            if !alive.clone().all(|c| c["alive"] == true) {
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue 'again;
            }
        }
        return;
    }
    panic!("the cells did not all see each other alive within 10 s");
}

/// The `paper` fleet (`vehicles` of it) driven over `cells` in `plan`, to the end.
async fn drive(cells: &[&Serve], plan: &str, vehicles: usize) -> LoadgenReport {
    let scenario = load_scenario("paper").unwrap();
    let net = scenario.build_network().unwrap();
    let plan = agdrp::cli::cells::load_cells(plan, &net, scenario.radio.rbs).unwrap();
    let mut lg = LoadgenConfig::new(String::new(), scenario);
    lg.city = Some(City {
        targets: cells.iter().map(|c| format!("http://{}", c.grpc)).collect(),
        plan: Arc::new(plan),
    });
    lg.vehicles = Some(vehicles);
    lg.id_prefix = "car".into();
    lg.duration = Some(Duration::from_secs(150));
    agdrp::loadgen::run(lg).await.expect("the city fleet ran")
}

/// Trips and their segments in the shared SQLite file at `url`.
async fn trips_and_segments(
    url: &str,
) -> (Vec<(String, String, i64, String)>, Vec<(String, i64, i64)>) {
    let mut db = sqlx::SqliteConnection::connect(url).await.unwrap();
    let trips =
        sqlx::query_as("SELECT vehicle_id, session_id, cell, COALESCE(outcome, '') FROM trips")
            .fetch_all(&mut db)
            .await
            .unwrap();
    let segs = sqlx::query_as("SELECT session_id, cell, to_cell FROM trip_segments ORDER BY id")
        .fetch_all(&mut db)
        .await
        .unwrap();
    (trips, segs)
}

fn handovers(scrape: &str, direction: &str, outcome: &str) -> f64 {
    sample(
        scrape,
        &format!("agdrp_handovers_total{{direction=\"{direction}\",outcome=\"{outcome}\"}}"),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_crossing_two_cells_is_handed_over_and_keeps_one_trip_per_vehicle() {
    let nats = Nats::start();
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/city.db", dir.path().display());
    let c0 = cell(&nats, 0, "1x2", &db);
    let c1 = cell(&nats, 1, "1x2", &db);
    all_alive(&[&c0, &c1]).await;
    let report = drive(&[&c0, &c1], "1x2", 40).await;
    eprintln!("{}", report.render());
    assert_eq!(report.arrived, 40, "{}", report.render());
    assert_eq!(report.server_arrived, 40, "{}", report.render());
    assert!(
        report.handovers > 0,
        "no vehicle crossed: {}",
        report.render()
    );
    assert_eq!(report.handovers_failed, 0, "{}", report.render());
    assert!(
        !report
            .errors_by_status
            .0
            .keys()
            .any(|k| k.starts_with("NextHop")),
        "{}",
        report.render()
    );
    let (m0, m1) = (
        get(c0.http, "/metrics").await.body,
        get(c1.http, "/metrics").await.body,
    );
    let out = handovers(&m0, "out", "ok") + handovers(&m1, "out", "ok");
    let inn = handovers(&m0, "in", "ok") + handovers(&m1, "in", "ok");
    assert_eq!(
        out, report.handovers as f64,
        "every redirect followed was let go"
    );
    assert_eq!(inn, report.handovers as f64, "and taken");
    for m in [&m0, &m1] {
        for why in ["timeout", "no_stream", "conflict", "nats"] {
            assert_eq!(handovers(m, "out", why), 0.0, "out {why}");
        }
        assert_eq!(handovers(m, "in", "refused"), 0.0);
        assert_eq!(
            sample(m, "agdrp_attached_vehicles"),
            0.0,
            "nobody left behind"
        );
    }
    c1.stop();
    c0.stop();
    // One trip per vehicle, arrived, its final cell on the row; one segment per cell left.
    let (trips, segs) = trips_and_segments(&db).await;
    assert_eq!(trips.len(), 40, "{trips:?}");
    let mut per_vehicle: HashMap<&str, usize> = HashMap::new();
    for (v, _, _, outcome) in &trips {
        *per_vehicle.entry(v).or_default() += 1;
        assert_eq!(outcome, "arrived", "{v}");
    }
    assert!(per_vehicle.values().all(|&n| n == 1), "{per_vehicle:?}");
    assert_eq!(
        segs.len() as u64,
        report.handovers,
        "a segment per handover"
    );
    let last_cell: HashMap<&str, i64> = trips.iter().map(|t| (t.1.as_str(), t.2)).collect();
    let mut by_session: HashMap<&str, Vec<(i64, i64)>> = HashMap::new();
    for (s, from, to) in &segs {
        by_session.entry(s).or_default().push((*from, *to));
    }
    for (s, chain) in by_session {
        for w in chain.windows(2) {
            assert_eq!(w[0].1, w[1].0, "{s}: segments follow each other");
        }
        assert_eq!(
            chain.last().unwrap().1,
            last_cell[s],
            "{s}: ends where its row says"
        );
    }
}

#[test]
fn the_paper_grid_in_two_cells_puts_roads_on_both_sides() {
    // The premise of the crossing test: the 1x2 plan splits `paper` so that routes cross.
    let net = load_scenario("paper").unwrap().build_network().unwrap();
    let plan: CellPlan = agdrp::cli::cells::load_cells("1x2", &net, 100).unwrap();
    let counts = plan.road_counts();
    assert!(counts.iter().all(|&n| n > 0), "{counts:?}");
}
