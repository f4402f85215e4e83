//! One owner, one set of figures: after several load-generator rounds on one server with a
//! database — so departed vehicles' records are reused by new ones — the dashboard's trip
//! statistics (its event frames), `/api/v1/summary`, the database and the load generator agree
//! exactly on the arrivals and their mean travel time, and on the counters.

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::LoadgenConfig;
use agdrp::store::{Store, TripOutcome, TripQuery};
use common::db::on_sqlite;
use common::server::Server;
use std::time::Duration;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(1.0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_summary_database_and_loadgen_agree_on_every_trip_after_records_are_reused() {
    on_sqlite(|url| async move {
        let mut cfg = common::server::tiny();
        cfg.time_scale = 20.0;
        // Records are reused 4 slots after a vehicle leaves: every round after the first
        // attaches into its predecessors' records.
        cfg.grant_grace_slots = 2;
        cfg.database = Some(url.as_str().into());
        cfg.shutdown_grace = Duration::from_secs(2);
        let server = Server::start_with(cfg).await;
        for _ in 0..400 {
            if server.cell.is_persisted() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        let (mut arrived, mut sum_s) = (0usize, 0.0f64);
        for (round, seed) in [11u64, 12, 13, 14].into_iter().enumerate() {
            let mut lg = LoadgenConfig::new(server.url(), load_scenario("tiny").unwrap());
            lg.seed = Some(seed);
            lg.id_prefix = format!("round{round}");
            lg.duration = Some(Duration::from_secs(60));
            let r = agdrp::loadgen::run(lg).await.unwrap();
            assert_eq!(r.errors, 0, "{r:#?}");
            assert_eq!(r.server_arrived, r.arrived, "{r:#?}");
            arrived += r.server_arrived;
            sum_s += r.server_mean_travel_time_s.unwrap_or(0.0) * r.server_arrived as f64;
        }
        assert!(
            arrived >= 20,
            "four rounds of tiny's fleet arrive: {arrived}"
        );
        let loadgen_mean = sum_s / arrived as f64;

        let summary = common::http::get_json(server.http, "/api/v1/summary").await;
        let mut events = common::http::EventStream::open(server.http, "/api/v1/events").await;
        let frame = events.next("frame").await.expect("a dashboard frame");
        for (what, s) in [("summary", &summary), ("frame", &frame["summary"])] {
            assert_eq!(s["arrived"], arrived, "{what}: {s}");
            assert_eq!(s["trips"]["arrivals"], arrived, "{what}: {s}");
            let mean = s["trips"]["mean_realised_travel_time_s"].as_f64().unwrap();
            assert!(
                close(mean, loadgen_mean),
                "{what} {mean} vs loadgen {loadgen_mean}"
            );
        }
        let records = server.cell.glance().unwrap().records;
        assert!(
            records < arrived,
            "{records} records for {arrived} trips: none was reused"
        );
        let next_hops = server.cell.metrics().next_hops_total();
        assert_eq!(summary["next_hops"], next_hops);
        server.shutdown().await;

        let store = Store::open(&url).await.unwrap();
        let trips = store
            .trips(&TripQuery {
                page_size: 1000,
                ..TripQuery::default()
            })
            .await
            .unwrap();
        let done: Vec<f64> = trips
            .items
            .iter()
            .filter(|t| t.outcome == Some(TripOutcome::Arrived))
            .map(|t| t.travel_time_s.expect("an arrival has a travel time"))
            .collect();
        assert_eq!(done.len(), arrived, "{trips:#?}");
        let db_mean = done.iter().sum::<f64>() / done.len() as f64;
        assert!(
            close(db_mean, loadgen_mean),
            "database {db_mean} vs loadgen {loadgen_mean}"
        );
    })
    .await;
}
