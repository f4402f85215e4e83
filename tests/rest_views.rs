//! The REST API's views of the live cell — `/api/v1/summary`, `/network`, `/roads`,
//! `/policy` and `/vehicles` (paged) — and a finished trip's travel times in the summary, on
//! the real server in-process (gRPC and HTTP on 127.0.0.1:0), fed by gRPC vehicles.
//!
//! Same set-up as tests/server.rs: the `tiny` scenario (2×3 grid, 14 links, 2 RBs), 100 ms
//! slots run 10× fast, every await bounded by `within`, no fixed sleeps (polls are bounded).

mod common;

use agdrp::api::pb;
use common::http::get;
use common::rest::{self, at, attach, on_link, report_on_next_grant};
use common::server::{grants, now_ms, within};
use std::time::Duration;

#[tokio::test]
async fn summary_network_roads_and_policy_describe_the_live_cell() {
    let server = rest::start(None).await;
    let mut c = server.client().await;
    for (id, to) in [("a", "r1c2"), ("b", "r1c1"), ("c", "r0c2")] {
        attach(&mut c, id, "r0c0", to).await;
    }
    report_on_next_grant(&mut c, "a", 1, on_link("r0c0->r0c1", 216.5)).await;

    let s = server.json("/api/v1/summary").await;
    assert_eq!(s["vehicles"], 3, "{s}");
    assert_eq!(s["rbs"], 2);
    assert_eq!(s["slot_ms"], 100.0);
    assert_eq!(s["aoi_bound_slots"], 0.25, "(3/2 − 1)/2: {s}");
    assert!(s["slot"].as_u64().unwrap() > 0);
    assert!(s["mean_aoi_slots"].as_f64().unwrap() >= 0.0);
    assert!((0.0..=1.0).contains(&s["rb_utilisation"].as_f64().unwrap()));
    assert!(s["mean_estimated_link_travel_time_s"].as_f64().unwrap() > 0.0);
    assert_eq!(s["policy"]["name"], "aoi-aware");
    assert_eq!(s["policy"]["scheduler"], "round-robin");
    assert_eq!(s["reports_accepted"], 1);
    assert_eq!(s["trips"]["arrivals"], 0);
    assert!(s["trips"]["mean_realised_travel_time_s"].is_null());

    let n = server.json("/api/v1/network").await;
    assert_eq!(n["scenario"], "tiny");
    assert_eq!(n["intersections"].as_array().unwrap().len(), 6);
    assert_eq!(n["links"].as_array().unwrap().len(), 14);
    assert_eq!(n["links"][0]["name"], "r0c0->r0c1");
    assert_eq!(n["bounds"], serde_json::json!([0.0, 0.0, 866.0, 250.0]));
    assert_eq!(n["base_station"]["x_m"], 433.0);
    assert_eq!(
        n["banned_turns"],
        serde_json::json!([]),
        "a grid bans no turn"
    );

    let r = server.json("/api/v1/roads").await;
    let roads = r["roads"].as_array().unwrap();
    assert_eq!(roads.len(), 14);
    for (i, road) in roads.iter().enumerate() {
        assert_eq!(road["id"], i);
        let name = road["name"].as_str().unwrap();
        assert_eq!(
            name,
            format!(
                "{}->{}",
                road["from"].as_str().unwrap(),
                road["to"].as_str().unwrap()
            )
        );
        assert!(
            road["true_flow"].is_null() && road["true_travel_time_s"].is_null(),
            "{road}"
        );
        assert!(road["estimated_travel_time_s"].as_f64().unwrap() > 0.0);
        assert!(road["estimated_travel_time_sd_s"].as_f64().unwrap() >= 0.0);
        let flow = if name == "r0c0->r0c1" { 1.0 } else { 0.0 };
        assert_eq!(road["estimated_flow"], flow, "{road}");
    }
    // By name (`>` percent-encoded: it is not allowed raw in a URI) and by index.
    for path in ["r0c0-%3Er0c1", "r0c0-%3er0c1", "0"] {
        let one = server.json(&format!("/api/v1/roads/{path}")).await;
        assert_eq!(one["name"], "r0c0->r0c1");
        assert_eq!(one["estimated_flow"], 1.0);
        assert!(one["estimated_capacity"].as_f64().unwrap() > 0.0);
        assert!(one["aoi_sum_slots"].as_f64().unwrap() >= 0.0);
        assert!(one["congestion"].as_f64().unwrap() > 0.0);
    }
    for bad in ["r0c0-%3Er1c2", "nowhere", "14", "-1"] {
        get(server.http, &format!("/api/v1/roads/{bad}"))
            .await
            .problem(404, Some("id"));
    }

    let p = server.json("/api/v1/policy").await;
    assert_eq!(
        (p["name"].as_str(), p["kind"].as_str()),
        (Some("aoi-aware"), Some("analytic"))
    );
    assert_eq!(p["fallback"], "aoi-aware");
    assert!(
        p["route_decoding"].is_null() && p["backend"].is_null(),
        "an analytic router decodes nothing and runs no actor: {p}"
    );
    server.shutdown().await;
}

#[tokio::test]
async fn vehicles_page_through_every_vehicle_exactly_once() {
    let server = rest::start(None).await;
    let mut c = server.client().await;
    let ids: Vec<String> = (0..25).map(|i| format!("car-{i:02}")).collect();
    for id in &ids {
        attach(&mut c, id, "r0c0", "r1c2").await;
    }
    report_on_next_grant(&mut c, "car-07", 1, on_link("r0c0->r1c0", 100.0)).await;

    let mut seen = Vec::new();
    let mut token: Option<String> = None;
    let mut pages = 0;
    loop {
        let path = match &token {
            Some(t) => format!("/api/v1/vehicles?page_size=7&page_token={t}"),
            None => "/api/v1/vehicles?page_size=7".to_owned(),
        };
        let page = server.json(&path).await;
        pages += 1;
        assert_eq!(page["total"], 25);
        let vs = page["vehicles"].as_array().unwrap();
        assert!(vs.len() <= 7);
        seen.extend(vs.iter().map(|v| v["id"].as_str().unwrap().to_owned()));
        match page["next_page_token"].as_str() {
            Some(t) => token = Some(t.to_owned()),
            None => break,
        }
        assert!(pages < 10, "paging does not end");
    }
    assert_eq!(pages, 4, "7 + 7 + 7 + 4");
    assert_eq!(seen, ids, "every vehicle exactly once, in id order");
    let all = server.json("/api/v1/vehicles").await;
    assert_eq!(
        all["vehicles"].as_array().unwrap().len(),
        25,
        "default page size 100"
    );
    assert!(all["next_page_token"].is_null());

    let v = server.json("/api/v1/vehicles/car-07").await;
    assert_eq!(v["id"], "car-07");
    assert_eq!(
        (v["origin"].as_str(), v["destination"].as_str()),
        (Some("r0c0"), Some("r1c2"))
    );
    assert_eq!(v["position"]["kind"], "on_link");
    assert_eq!(v["position"]["link"], "r0c0->r1c0");
    assert_eq!(v["position"]["offset_m"], 100.0);
    assert_eq!(
        (v["position"]["x_m"].as_f64(), v["position"]["y_m"].as_f64()),
        (Some(0.0), Some(100.0))
    );
    assert_eq!(v["last_seq"], 1);
    let other = server.json("/api/v1/vehicles/car-08").await;
    assert_eq!(other["position"]["kind"], "at_intersection");
    assert_eq!(other["position"]["intersection"], "r0c0");
    assert!(
        other["aoi_slots"].as_u64().unwrap() >= 5,
        "never reported: {other}"
    );
    assert!(other["last_seq"].is_null());

    get(server.http, "/api/v1/vehicles/ghost")
        .await
        .problem(404, Some("id"));
    for bad in ["0", "1001", "-3", "many", ""] {
        get(server.http, &format!("/api/v1/vehicles?page_size={bad}"))
            .await
            .problem(400, Some("page_size"));
    }
    for bad in ["junk", "v1.zz", "v1.", "v2.6361722d3031"] {
        get(server.http, &format!("/api/v1/vehicles?page_token={bad}"))
            .await
            .problem(400, Some("page_token"));
    }
    get(server.http, "/api/v1/vehicles?pagesize=5")
        .await
        .problem(400, Some("pagesize"));
    get(server.http, "/api/v1/vehicles?page_size=5&page_size=6")
        .await
        .problem(400, Some("page_size"));
    server.shutdown().await;
}

#[tokio::test]
async fn an_arrival_counts_as_a_trip_with_estimated_and_realised_travel_times() {
    let server = rest::start(None).await;
    let mut c = server.client().await;
    attach(&mut c, "t1", "r0c0", "r0c1").await;
    // Let the tracker see the vehicle before it arrives (it looks every 50 ms).
    let mut stream = grants(&mut c, "t1").await;
    let mut g = within(stream.message()).await.unwrap().unwrap();
    while g.aoi_slots < 10 {
        g = within(stream.message()).await.unwrap().unwrap();
    }
    let r = within(c.report(pb::ReportRequest {
        vehicle_id: "t1".into(),
        position: Some(at("r0c1")),
        speed_mps: 10.0,
        vehicle_time_ms: now_ms(),
        slot: g.slot,
        rb: g.rb,
        seq: 1,
        session_token: String::new(),
    }))
    .await
    .unwrap()
    .into_inner();
    assert!(r.arrived);
    let trips = within(async {
        loop {
            let s = server.json("/api/v1/summary").await;
            if s["trips"]["arrivals"] == 1 {
                return s["trips"].clone();
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    let est = trips["mean_estimated_travel_time_s"].as_f64().unwrap();
    let real = trips["mean_realised_travel_time_s"].as_f64().unwrap();
    assert!(
        (est - 433.0 / 13.9).abs() < 5.0,
        "free-flow r0c0->r0c1 ≈ 31 s: {trips}"
    );
    // Attached at slot s0 (age 5), reported in slot g.slot at age ≥ 10: ≥ 0.5 s of model time.
    assert!((0.5..60.0).contains(&real), "{trips}");
    assert_eq!(trips["recent"], 1);
    server.shutdown().await;
}
