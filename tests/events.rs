//! The live event stream, `GET /api/v1/events` (server-sent events): its frames describe the
//! cell and end on shutdown, and a big fleet is sampled in frames (and paged in full by
//! `/api/v1/vehicles`) — on the real server in-process, fed by gRPC vehicles.
//!
//! Same set-up as tests/server.rs: the `tiny` scenario (2×3 grid, 14 links, 2 RBs), 100 ms
//! slots run 10× fast, every await bounded by `within`, no fixed sleeps.

mod common;

use common::http::EventStream;
use common::rest::{self, attach, on_link, report_on_next_grant};
use common::server::within;
use std::collections::HashSet;
use std::time::Duration;

#[tokio::test]
async fn events_stream_frames_and_end_on_shutdown() {
    let server = rest::start(None).await;
    let mut c = server.client().await;
    attach(&mut c, "e1", "r0c0", "r1c2").await;
    attach(&mut c, "e2", "r0c0", "r1c1").await;
    report_on_next_grant(&mut c, "e1", 1, on_link("r0c0->r0c1", 300.0)).await;
    let mut ev = EventStream::open(server.http, "/api/v1/events").await;
    let f1 = ev.next("frame").await.expect("a frame");
    let f2 = ev.next("frame").await.expect("a second frame");
    assert!(
        f2["seq"].as_u64() > f1["seq"].as_u64(),
        "{} {}",
        f1["seq"],
        f2["seq"]
    );
    assert!(f2["slot"].as_u64() >= f1["slot"].as_u64());
    for f in [&f1, &f2] {
        assert_eq!(f["summary"]["vehicles"], 2, "{f}");
        for k in ["flow", "congestion", "travel_time_s", "aoi_sum_slots"] {
            assert_eq!(f["links"][k].as_array().unwrap().len(), 14, "{k}");
        }
        assert_eq!(f["links"]["flow"][0], 1.0);
        assert_eq!(f["intersection_vehicles"].as_array().unwrap().len(), 6);
        assert_eq!(f["intersection_vehicles"][0], 1, "e2 waits at r0c0");
        assert_eq!(f["vehicles"]["total"], 2);
        assert_eq!(f["vehicles"]["sampled"], false);
        let mut dots: Vec<(f64, f64)> = f["vehicles"]["dots"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| (d[0].as_f64().unwrap(), d[1].as_f64().unwrap()))
            .collect();
        dots.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(dots, vec![(0.0, 0.0), (300.0, 0.0)]);
    }
    // Shutdown ends the stream (the server does not wait on it for its grace).
    let begun = std::time::Instant::now();
    server.shutdown().await;
    while ev.next("frame").await.is_some() {}
    assert!(
        begun.elapsed() < Duration::from_secs(5),
        "{:?}",
        begun.elapsed()
    );
}

#[tokio::test]
async fn a_big_fleet_is_sampled_in_frames_and_paged_in_full() {
    let server = rest::start(None).await;
    let mut c = server.client().await;
    let n = 2500;
    let names = ["r0c1", "r0c2", "r1c0", "r1c1", "r1c2"];
    let mut tasks = Vec::new();
    for k in 0..10 {
        let mut c = c.clone();
        tasks.push(tokio::spawn(async move {
            for i in (k..n).step_by(10) {
                attach(&mut c, &format!("v{i:05}"), "r0c0", names[i % 5]).await;
            }
        }));
    }
    for t in tasks {
        within(t).await.unwrap();
    }
    let mut ev = EventStream::open(server.http, "/api/v1/events").await;
    let f = loop {
        let f = ev.next("frame").await.expect("a frame");
        if f["vehicles"]["total"] == n {
            break f;
        }
    };
    let dots = f["vehicles"]["dots"].as_array().unwrap().len();
    assert!((1000..=2000).contains(&dots), "{dots} dots");
    assert_eq!(f["vehicles"]["sampled"], true);
    assert_eq!(f["intersection_vehicles"][0], n);
    drop(ev);

    let mut seen = HashSet::new();
    let mut path = "/api/v1/vehicles?page_size=1000".to_owned();
    loop {
        let page = server.json(&path).await;
        for v in page["vehicles"].as_array().unwrap() {
            assert!(
                seen.insert(v["id"].as_str().unwrap().to_owned()),
                "{v} twice"
            );
        }
        match page["next_page_token"].as_str() {
            Some(t) => path = format!("/api/v1/vehicles?page_size=1000&page_token={t}"),
            None => break,
        }
    }
    assert_eq!(seen.len(), n);
    let _ = &mut c;
    server.shutdown().await;
}
