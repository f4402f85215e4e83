//! The REST API, its OpenAPI document and the live event stream, on the real server in-process
//! (gRPC and HTTP on 127.0.0.1:0), fed by gRPC vehicles.
//!
//! Same set-up as tests/server.rs: the `tiny` scenario (2×3 grid, 14 links, 2 RBs), 100 ms
//! slots run 10× fast, every await bounded by [`within`], no fixed sleeps (polls are bounded).

mod common;

use agdrp::api::pb;
use agdrp::api::pb::base_station_client::BaseStationClient;
use agdrp::api::pb::report_request::Position;
use agdrp::server::ServerConfig;
use common::server::{grants, now_ms, within, Server};
use serde_json::Value;
use std::collections::{BTreeSet, HashSet};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tonic::transport::Channel;

const TOKEN: &str = "s3cret-admin-token";

fn config(token: Option<&str>) -> ServerConfig {
    let mut cfg = common::server::tiny();
    cfg.admin_token = token.map(str::to_owned);
    cfg
}

impl Server {
    async fn start(token: Option<&str>) -> Server {
        let s = Server::start_with(config(token)).await;
        within(async {
            while get(s.http, "/readyz").await.status != 200 {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        })
        .await;
        s
    }

    async fn json(&self, path: &str) -> Value {
        let r = get(self.http, path).await;
        assert_eq!(r.status, 200, "GET {path}: {}", r.body);
        assert_eq!(r.header("content-type"), Some("application/json"), "{path}");
        serde_json::from_str(&r.body).unwrap()
    }
}

struct Resp {
    status: u16,
    headers: Vec<(String, String)>,
    body: String,
}

impl Resp {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// Asserts an RFC 9457 problem with `status` (and `field`, if given); returns its body.
    fn problem(&self, status: u16, field: Option<&str>) -> Value {
        assert_eq!(self.status, status, "{}", self.body);
        assert_eq!(
            self.header("content-type"),
            Some("application/problem+json"),
            "{}",
            self.body
        );
        let p: Value = serde_json::from_str(&self.body).unwrap();
        assert_eq!(p["status"], status, "{p}");
        for k in ["type", "title", "detail"] {
            assert!(p[k].as_str().is_some_and(|s| !s.is_empty()), "{k}: {p}");
        }
        assert!(p["type"]
            .as_str()
            .unwrap()
            .starts_with("urn:agdrp:problem:"));
        if let Some(f) = field {
            assert_eq!(p["field"], f, "{p}");
        }
        p
    }
}

fn parse_head(head: &str) -> (u16, Vec<(String, String)>) {
    let mut lines = head.lines();
    let status = lines
        .next()
        .and_then(|l| l.split(' ').nth(1))
        .and_then(|c| c.parse().ok())
        .expect("a status line");
    let headers = lines
        .filter_map(|l| {
            let (k, v) = l.split_once(':')?;
            Some((k.trim().to_owned(), v.trim().to_owned()))
        })
        .collect();
    (status, headers)
}

fn dechunk(mut raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(nl) = raw.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let size_line = std::str::from_utf8(&raw[..nl]).unwrap();
        let size = usize::from_str_radix(size_line.split(';').next().unwrap().trim(), 16).unwrap();
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&raw[nl + 2..nl + 2 + size]);
        raw = &raw[nl + 2 + size + 2..];
    }
}

/// One HTTP/1.1 request over a fresh connection.
async fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> Resp {
    within(async {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
        for (k, v) in headers {
            req.push_str(&format!("{k}: {v}\r\n"));
        }
        if !body.is_empty() || method == "PUT" {
            req.push_str(&format!("Content-Length: {}\r\n", body.len()));
        }
        req.push_str("\r\n");
        req.push_str(body);
        s.write_all(req.as_bytes()).await.unwrap();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).await.unwrap();
        let split = raw
            .windows(4)
            .position(|w| w == b"\r\n\r\n")
            .expect("a complete response");
        let head = String::from_utf8(raw[..split].to_vec()).unwrap();
        let (status, headers) = parse_head(&head);
        let mut body = raw[split + 4..].to_vec();
        let chunked = headers.iter().any(|(k, v)| {
            k.eq_ignore_ascii_case("transfer-encoding") && v.eq_ignore_ascii_case("chunked")
        });
        if chunked {
            body = dechunk(&body);
        }
        Resp {
            status,
            headers,
            body: String::from_utf8(body).expect("UTF-8 body"),
        }
    })
    .await
}

async fn get(addr: SocketAddr, path: &str) -> Resp {
    request(addr, "GET", path, &[], "").await
}

/// An open `GET /api/v1/events`: yields the `data:` of each `event: frame`.
struct Events {
    reader: BufReader<tokio::net::TcpStream>,
    pending: String,
}

impl Events {
    async fn open(addr: SocketAddr) -> Events {
        let mut s = within(tokio::net::TcpStream::connect(addr)).await.unwrap();
        let req = format!(
            "GET /api/v1/events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n"
        );
        s.write_all(req.as_bytes()).await.unwrap();
        let mut reader = BufReader::new(s);
        let mut head = String::new();
        loop {
            let mut line = String::new();
            within(reader.read_line(&mut line)).await.unwrap();
            if line == "\r\n" || line.is_empty() {
                break;
            }
            head.push_str(&line);
        }
        let (status, headers) = parse_head(&head);
        assert_eq!(status, 200, "{head}");
        let ct = headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case("content-type"))
            .map(|(_, v)| v.as_str());
        assert_eq!(ct, Some("text/event-stream"), "{head}");
        Events {
            reader,
            pending: String::new(),
        }
    }

    /// The next chunk of the (chunked) body; None at its end.
    async fn chunk(&mut self) -> Option<String> {
        let mut size = String::new();
        if within(self.reader.read_line(&mut size)).await.ok()? == 0 {
            return None;
        }
        let n = usize::from_str_radix(size.trim(), 16).ok()?;
        if n == 0 {
            return None;
        }
        let mut buf = vec![0; n + 2];
        within(self.reader.read_exact(&mut buf)).await.ok()?;
        buf.truncate(n);
        Some(String::from_utf8(buf).unwrap())
    }

    /// The next frame's JSON; None when the stream ends.
    async fn frame(&mut self) -> Option<Value> {
        loop {
            while let Some(end) = self.pending.find("\n\n") {
                let event: String = self.pending.drain(..end + 2).collect();
                if !event.lines().any(|l| l == "event: frame") {
                    continue; // keep-alive comments
                }
                let data: String = event
                    .lines()
                    .filter_map(|l| l.strip_prefix("data: "))
                    .collect();
                return Some(serde_json::from_str(&data).unwrap());
            }
            let c = self.chunk().await?;
            self.pending.push_str(&c);
        }
    }
}

async fn attach(c: &mut BaseStationClient<Channel>, id: &str, from: &str, to: &str) {
    within(c.attach(pb::AttachRequest {
        vehicle_id: id.into(),
        origin: from.into(),
        destination: to.into(),
    }))
    .await
    .unwrap();
}

async fn report_on_next_grant(c: &mut BaseStationClient<Channel>, id: &str, seq: u64, p: Position) {
    let mut s = grants(c, id).await;
    let g = within(s.message()).await.unwrap().expect("a grant");
    within(c.report(pb::ReportRequest {
        vehicle_id: id.into(),
        position: Some(p),
        speed_mps: 10.0,
        vehicle_time_ms: now_ms(),
        slot: g.slot,
        rb: g.rb,
        seq,
    }))
    .await
    .unwrap();
}

fn on_link(link: &str, offset_m: f64) -> Position {
    Position::OnLink(pb::OnLink {
        link_id: link.into(),
        offset_m,
    })
}

fn at(name: &str) -> Position {
    Position::AtIntersection(pb::AtIntersection { name: name.into() })
}

#[tokio::test]
async fn summary_network_roads_and_policy_describe_the_live_cell() {
    let server = Server::start(None).await;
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
    let server = Server::start(None).await;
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
async fn unknown_routes_and_methods_are_problems() {
    let server = Server::start(None).await;
    let p = get(server.http, "/api/v1/nope").await.problem(404, None);
    assert_eq!(p["type"], "urn:agdrp:problem:no-such-route");
    get(server.http, "/nope").await.problem(404, None);
    let r = request(server.http, "POST", "/api/v1/summary", &[], "{}").await;
    let p = r.problem(405, None);
    assert_eq!(p["type"], "urn:agdrp:problem:method-not-allowed");
    get(server.http, "/api/v1/summary?x=1")
        .await
        .problem(400, Some("x"));
    // The operations endpoints are unchanged.
    assert_eq!(get(server.http, "/healthz").await.status, 200);
    let m = get(server.http, "/metrics").await;
    assert_eq!(m.status, 200);
    assert!(m.body.contains("agdrp_attached_vehicles"));
    server.shutdown().await;
}

#[tokio::test]
async fn trips_and_decisions_validate_their_filters() {
    let server = Server::start(None).await;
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

#[tokio::test]
async fn a_policy_swap_needs_the_admin_token() {
    let body = r#"{"policy": "travel-time"}"#;
    let json = ("Content-Type", "application/json");

    let open = Server::start(None).await;
    let p = request(
        open.http,
        "PUT",
        "/api/v1/policy",
        &[json, ("Authorization", "Bearer whatever-token")],
        body,
    )
    .await
    .problem(403, None);
    assert_eq!(p["type"], "urn:agdrp:problem:admin-disabled");
    open.shutdown().await;

    let server = Server::start(Some(TOKEN)).await;
    let r = request(server.http, "PUT", "/api/v1/policy", &[json], body).await;
    r.problem(401, Some("Authorization"));
    assert!(r.header("www-authenticate").unwrap().starts_with("Bearer"));
    let wrong = ("Authorization", "Bearer not-the-token");
    request(server.http, "PUT", "/api/v1/policy", &[json, wrong], body)
        .await
        .problem(401, Some("Authorization"));
    let auth = format!("Bearer {TOKEN}");
    let ok = ("Authorization", auth.as_str());
    for (bad, field) in [
        (r#"{"policy": "no-such-policy.safetensors"}"#, "policy"),
        (r#"{"policy": ""}"#, "policy"),
        (r#"{"polcy": "travel-time"}"#, "policy"),
        ("not json", "policy"),
    ] {
        request(server.http, "PUT", "/api/v1/policy", &[json, ok], bad)
            .await
            .problem(400, Some(field));
    }
    request(
        server.http,
        "PUT",
        "/api/v1/policy",
        &[("Content-Type", "text/plain"), ok],
        body,
    )
    .await
    .problem(400, Some("Content-Type"));
    let huge = format!(r#"{{"policy": "{}"}}"#, "x".repeat(20_000));
    request(server.http, "PUT", "/api/v1/policy", &[json, ok], &huge)
        .await
        .problem(413, None);
    assert_eq!(
        server.json("/api/v1/policy").await["name"],
        "aoi-aware",
        "refusals change nothing"
    );

    let r = request(server.http, "PUT", "/api/v1/policy", &[json, ok], body).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let p: Value = serde_json::from_str(&r.body).unwrap();
    assert_eq!(
        (p["name"].as_str(), p["kind"].as_str()),
        (Some("travel-time"), Some("analytic"))
    );
    assert_eq!(server.json("/api/v1/policy").await["name"], "travel-time");
    assert_eq!(
        server.json("/api/v1/summary").await["policy"]["name"],
        "travel-time"
    );
    server.shutdown().await;
}

#[tokio::test]
async fn the_openapi_document_lists_every_route_and_only_those() {
    let server = Server::start(None).await;
    let doc = server.json("/api/v1/openapi.json").await;
    assert!(
        doc["openapi"].as_str().unwrap().starts_with("3."),
        "{}",
        doc["openapi"]
    );
    assert!(doc["components"]["schemas"]["Problem"].is_object());
    assert!(doc["components"]["securitySchemes"]["admin_token"].is_object());
    let mut documented = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in ["get", "put", "post", "delete", "patch", "head", "options"] {
            if let Some(op) = item.get(method) {
                documented.insert((method.to_uppercase(), path.clone()));
                assert!(
                    op["responses"]["200"].is_object(),
                    "{method} {path} has no 200"
                );
            }
        }
    }
    let registered: BTreeSet<(String, String)> = agdrp::server::http::ROUTES
        .iter()
        .map(|r| (r.method.to_string(), r.path.to_owned()))
        .collect();
    assert_eq!(
        registered, documented,
        "registered routes vs the OpenAPI document"
    );

    // Every documented route is really served: none falls through to the 404/405 fallback.
    for (method, path) in &documented {
        if path == "/api/v1/events" {
            continue; // a stream: its own test
        }
        let concrete = path.replace("{id}", "0");
        let r = request(
            server.http,
            method,
            &concrete,
            &[("Content-Type", "application/json")],
            "{}",
        )
        .await;
        let fallback = r.body.contains("no-such-route") || r.body.contains("method-not-allowed");
        assert!(!fallback, "{method} {path}: {} {}", r.status, r.body);
    }
    // Required parameters are documented.
    let params = doc["paths"]["/api/v1/vehicles"]["get"]["parameters"]
        .as_array()
        .unwrap();
    let names: HashSet<&str> = params.iter().filter_map(|p| p["name"].as_str()).collect();
    assert_eq!(names, HashSet::from(["page_size", "page_token"]));
    server.shutdown().await;
}

#[tokio::test]
async fn events_stream_frames_and_end_on_shutdown() {
    let server = Server::start(None).await;
    let mut c = server.client().await;
    attach(&mut c, "e1", "r0c0", "r1c2").await;
    attach(&mut c, "e2", "r0c0", "r1c1").await;
    report_on_next_grant(&mut c, "e1", 1, on_link("r0c0->r0c1", 300.0)).await;
    let mut ev = Events::open(server.http).await;
    let f1 = ev.frame().await.expect("a frame");
    let f2 = ev.frame().await.expect("a second frame");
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
    while ev.frame().await.is_some() {}
    assert!(
        begun.elapsed() < Duration::from_secs(5),
        "{:?}",
        begun.elapsed()
    );
}

#[tokio::test]
async fn a_big_fleet_is_sampled_in_frames_and_paged_in_full() {
    let server = Server::start(None).await;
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
    let mut ev = Events::open(server.http).await;
    let f = loop {
        let f = ev.frame().await.expect("a frame");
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

#[tokio::test]
async fn an_arrival_counts_as_a_trip_with_estimated_and_realised_travel_times() {
    let server = Server::start(None).await;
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

    let cell = agdrp::server::CellHandle::new(config(None)).unwrap();
    let serving = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let app = agdrp::server::http::router_with_store(cell, serving, Some(store));
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let http = l.local_addr().unwrap();
    let task = tokio::spawn(async move { axum::serve(l, app).await });
    let json = |path: String| async move {
        let r = get(http, &path).await;
        assert_eq!(r.status, 200, "GET {path}: {}", r.body);
        serde_json::from_str::<Value>(&r.body).unwrap()
    };

    // car-a's 5 trips, 2 per page, newest first, each exactly once.
    let mut seen = Vec::new();
    let mut path = "/api/v1/trips?vehicle_id=car-a&page_size=2".to_owned();
    loop {
        let page = json(path.clone()).await;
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
    let all = json("/api/v1/trips".into()).await;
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
    let window = json("/api/v1/trips?since_ms=2000&until_ms=4000".into()).await;
    let at: Vec<i64> = window["trips"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["attached_at_ms"].as_i64().unwrap())
        .collect();
    assert_eq!(at, vec![3000, 2000]);

    let d = json("/api/v1/decisions?vehicle_id=car-b".into()).await;
    let ds = d["decisions"].as_array().unwrap();
    assert_eq!(ds.len(), 3);
    assert_eq!(ds[0]["link"], "r0c0->r0c1");
    assert_eq!(ds[0]["latency_us"], 120);
    assert_eq!(ds[0]["policy"], "aoi-aware");
    let d = json("/api/v1/decisions?since_ms=7100&page_size=1".into()).await;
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
