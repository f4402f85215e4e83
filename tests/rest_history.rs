//! The REST API's history endpoints, `/api/v1/trips` and `/api/v1/decisions`: their filters
//! are validated (and need a database), and over an SQLite store with known rows they page
//! and filter what it holds.

mod common;

use common::http::{get, get_json};
use common::rest;

#[tokio::test]
async fn trips_and_decisions_validate_their_filters() {
    let server = rest::start(None).await;
    for ep in ["trips", "decisions"] {
        for (q, field) in [
            ("page_size=0", "page_size"),
            ("page_size=5000", "page_size"),
            ("since_ms=yesterday", "since_ms"),
            ("until_ms=1.5", "until_ms"),
            ("since_ms=100&until_ms=10", "until_ms"),
            ("vehicle_id=", "vehicle_id"),
            ("page_token=", "page_token"),
            ("vehicle=car-1", "vehicle"),
        ] {
            get(server.http, &format!("/api/v1/{ep}?{q}"))
                .await
                .problem(400, Some(field));
        }
        // This server has no database.
        get(
            server.http,
            &format!("/api/v1/{ep}?vehicle_id=car-1&since_ms=0"),
        )
        .await
        .problem(503, None);
    }
    server.shutdown().await;
}

/// `/api/v1/trips` and `/api/v1/decisions` on a router built over an SQLite store with known
/// rows (the router as `agdrp serve` builds it, without the gRPC side).
#[tokio::test]
async fn trips_and_decisions_page_and_filter_from_the_database() {
    use agdrp::store::{DecisionRow, Store, TripEnd, TripOutcome, TripStart, Write};
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("agdrp.db").display());
    let store = Store::open(&url).await.unwrap();
    store.migrate().await.unwrap();
    let mut writes = Vec::new();
    for i in 0..8i64 {
        let vehicle = if i < 5 { "car-a" } else { "car-b" };
        let session = format!("s{i}");
        writes.push(Write::TripStarted(TripStart {
            session_id: session.clone(),
            vehicle_id: vehicle.into(),
            origin: "r0c0".into(),
            destination: "r1c2".into(),
            attached_at_ms: 1000 * (i + 1),
            token_sha256: None,
        }));
        if i % 2 == 0 {
            writes.push(Write::TripEnded(TripEnd {
                session_id: session.clone(),
                ended_at_ms: 1000 * (i + 1) + 500,
                outcome: TripOutcome::Arrived,
                travel_time_s: Some(42.0 + i as f64),
                hops: 3,
            }));
        }
        writes.push(Write::Decision(DecisionRow {
            session_id: session,
            vehicle_id: vehicle.into(),
            slot: 10 * i as u64,
            decided_at_ms: 1000 * (i + 1) + 100,
            intersection: "r0c0".into(),
            link: "r0c0->r0c1".into(),
            estimated_link_s: 31.2,
            estimated_remaining_s: 40.0,
            uncertainty_s: 0.5,
            policy: "aoi-aware".into(),
            latency_us: 120,
            fallback: false,
        }));
    }
    store.apply(&writes).await.unwrap();

    let cell = agdrp::server::CellHandle::new(rest::config(None)).unwrap();
    let serving = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let app = agdrp::server::http::router_with_store(cell, serving, Some(store));
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let http = l.local_addr().unwrap();
    let task = tokio::spawn(async move { axum::serve(l, app).await });

    // car-a's 5 trips, 2 per page, newest first, each exactly once.
    let mut seen = Vec::new();
    let mut path = "/api/v1/trips?vehicle_id=car-a&page_size=2".to_owned();
    loop {
        let page = get_json(http, &path).await;
        for t in page["trips"].as_array().unwrap() {
            assert_eq!(t["vehicle_id"], "car-a");
            seen.push(t["attached_at_ms"].as_i64().unwrap());
        }
        match page["next_page_token"].as_str() {
            Some(tok) => {
                path = format!("/api/v1/trips?vehicle_id=car-a&page_size=2&page_token={tok}")
            }
            None => break,
        }
    }
    assert_eq!(seen, vec![5000, 4000, 3000, 2000, 1000]);
    let all = get_json(http, "/api/v1/trips").await;
    let trips = all["trips"].as_array().unwrap();
    assert_eq!(trips.len(), 8);
    let first = trips.last().unwrap();
    assert_eq!(
        (first["outcome"].as_str(), first["travel_time_s"].as_f64()),
        (Some("arrived"), Some(42.0))
    );
    assert_eq!(first["hops"], 3);
    assert!(
        trips[0]["outcome"].is_null() && trips[0]["ended_at_ms"].is_null(),
        "car-b's last trip is under way"
    );
    // Time filters: since inclusive, until exclusive.
    let window = get_json(http, "/api/v1/trips?since_ms=2000&until_ms=4000").await;
    let at: Vec<i64> = window["trips"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["attached_at_ms"].as_i64().unwrap())
        .collect();
    assert_eq!(at, vec![3000, 2000]);

    let d = get_json(http, "/api/v1/decisions?vehicle_id=car-b").await;
    let ds = d["decisions"].as_array().unwrap();
    assert_eq!(ds.len(), 3);
    assert_eq!(ds[0]["link"], "r0c0->r0c1");
    assert_eq!(ds[0]["latency_us"], 120);
    assert_eq!(ds[0]["policy"], "aoi-aware");
    let d = get_json(http, "/api/v1/decisions?since_ms=7100&page_size=1").await;
    assert_eq!(d["decisions"].as_array().unwrap().len(), 1);
    assert_eq!(d["decisions"][0]["decided_at_ms"], 8100);
    assert!(d["next_page_token"].is_string());

    for ep in ["trips", "decisions"] {
        get(http, &format!("/api/v1/{ep}?page_token=bogus"))
            .await
            .problem(400, Some("page_token"));
        get(http, &format!("/api/v1/{ep}?since_ms=5&until_ms=5"))
            .await
            .problem(400, Some("until_ms"));
    }
    task.abort();
}
