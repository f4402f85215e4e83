//! A city on loopback for the integration tests: cells of `paper` as real `agdrp serve
//! --cell` processes on one `nats-server`, sharing one SQLite file, and the load generator
//! driving a fleet over them (docs/CLUSTER.md).

use super::http::{get, get_json};
use super::nats::Nats;
use super::serve::{sample, Serve, OPEN_LIMITS};
use agdrp::cli::load_scenario;
use agdrp::loadgen::{city::City, LoadgenConfig, LoadgenReport};
use sqlx::Connection;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Cell `id` of `paper` in `plan` cells on `nats`, writing to `db`.
pub fn cell(nats: &Nats, id: u32, plan: &str, db: &str) -> Serve {
    cell_with(nats, id, plan, db, &[])
}

/// [`cell`] with `extra` flags.
pub fn cell_with(nats: &Nats, id: u32, plan: &str, db: &str, extra: &[&str]) -> Serve {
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
    args.extend(extra);
    Serve::start(None, &args)
}

/// Waits until every cell sees every other alive.
pub async fn all_alive(cells: &[&Serve]) {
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
pub async fn drive(cells: &[&Serve], plan: &str, vehicles: usize) -> LoadgenReport {
    let targets = cells.iter().map(|c| format!("http://{}", c.grpc)).collect();
    drive_targets(targets, plan, vehicles).await
}

/// [`drive`] over the cells at `targets` (gRPC URLs, by cell id).
pub async fn drive_targets(targets: Vec<String>, plan: &str, vehicles: usize) -> LoadgenReport {
    let scenario = load_scenario("paper").unwrap();
    let net = scenario.build_network().unwrap();
    let plan = agdrp::cli::cells::load_cells(plan, &net, scenario.radio.rbs).unwrap();
    let mut lg = LoadgenConfig::new(String::new(), scenario);
    lg.city = Some(City {
        targets,
        plan: Arc::new(plan),
    });
    lg.vehicles = Some(vehicles);
    lg.id_prefix = "car".into();
    lg.duration = Some(Duration::from_secs(150));
    agdrp::loadgen::run(lg).await.expect("the city fleet ran")
}

/// `/metrics`' `agdrp_handovers_total{direction, outcome}`.
pub fn handovers(scrape: &str, direction: &str, outcome: &str) -> f64 {
    sample(
        scrape,
        &format!("agdrp_handovers_total{{direction=\"{direction}\",outcome=\"{outcome}\"}}"),
    )
}

/// Waits (bounded) until `cell`'s `agdrp_handovers_total{direction, outcome}` reaches `n`.
pub async fn handovers_reach(cell: &Serve, direction: &str, outcome: &str, n: f64) {
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        let m = get(cell.http, "/metrics").await.body;
        if handovers(&m, direction, outcome) >= n {
            return;
        }
        assert!(
            Instant::now() < end,
            "{direction} {outcome} stayed below {n}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Trips and their segments in the shared SQLite file at `url`.
pub async fn trips_and_segments(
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
