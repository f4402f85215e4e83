//! The operations HTTP listener of the real server in-process on 127.0.0.1:0: `/healthz`,
//! `/readyz` and a `/metrics` scrape after real gRPC traffic, and `promtool check metrics` on
//! that scrape (promtool comes from Debian's `prometheus` package: `scripts/install-test-deps`).
//!
//! Same set-up as tests/server.rs: the `tiny` scenario (2×3 grid, 2 RBs), 100 ms slots run 10×
//! fast, every await bounded by [`within`], no fixed sleeps.

mod common;

use agdrp::api::pb;
use agdrp::api::pb::report_request::Position;
use agdrp::server::CellHandle;
use common::http::get;
use common::server::{next_grant, now_ms, within, Server};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use tonic::Code;

impl Server {
    async fn start() -> Server {
        Server::start_with(common::server::tiny()).await
    }
}

/// The value of the sample `series` (name plus labels exactly as exposed) in a scrape.
fn sample(scrape: &str, series: &str) -> f64 {
    scrape
        .lines()
        .find_map(|l| {
            let (name, value) = l.rsplit_once(' ')?;
            (name == series).then(|| value.parse::<f64>().unwrap())
        })
        .unwrap_or_else(|| panic!("{series} not in the scrape:\n{scrape}"))
}

fn report(id: &str, g: &pb::Grant, seq: u64, position: Position) -> pb::ReportRequest {
    pb::ReportRequest {
        vehicle_id: id.into(),
        position: Some(position),
        speed_mps: 10.0,
        vehicle_time_ms: now_ms(),
        slot: g.slot,
        rb: g.rb,
        seq,
        session_token: String::new(),
    }
}

/// Attach, grants, two good reports (at the origin, then on the chosen link), a refused report
/// (stale sequence number) and a next hop, on a fresh server; returns (server, scrape).
async fn scrape_after_traffic() -> (Server, String) {
    let server = Server::start().await;
    server.ready().await;
    let mut c = server.client().await;
    within(c.attach(pb::AttachRequest {
        vehicle_id: "car-1".into(),
        origin: "r0c0".into(),
        destination: "r1c2".into(),
    }))
    .await
    .unwrap();
    let mut stream = within(c.grants(pb::GrantsRequest {
        vehicle_id: "car-1".into(),
    }))
    .await
    .unwrap()
    .into_inner();
    let at = Position::AtIntersection(pb::AtIntersection {
        name: "r0c0".into(),
    });
    let g = next_grant(&mut stream).await;
    within(c.report(report("car-1", &g, 1, at))).await.unwrap();
    let h = within(c.next_hop(pb::NextHopRequest {
        vehicle_id: "car-1".into(),
        at: "r0c0".into(),
    }))
    .await
    .unwrap()
    .into_inner();
    let on = Position::OnLink(pb::OnLink {
        link_id: h.link.clone(),
        offset_m: 1.0,
    });
    let g2 = loop {
        let g2 = next_grant(&mut stream).await;
        if g2.slot > g.slot {
            break g2;
        }
    };
    within(c.report(report("car-1", &g2, 2, on.clone())))
        .await
        .unwrap();
    let refused = within(c.report(report("car-1", &g2, 2, on)))
        .await
        .unwrap_err();
    assert_eq!(refused.code(), Code::FailedPrecondition, "{refused:?}");
    let r = get(server.http, "/metrics").await;
    assert_eq!(r.status, 200, "{}", r.body);
    let content_type = r.header("content-type").unwrap_or_default();
    assert!(content_type.starts_with("text/plain"), "{content_type}");
    drop(stream);
    (server, r.body)
}

#[tokio::test]
async fn healthz_and_readyz_follow_the_process_and_the_grpc_health() {
    let server = Server::start().await;
    let r = get(server.http, "/healthz").await;
    assert_eq!(r.status, 200, "{}", r.body);
    server.ready().await;
    assert_eq!(get(server.http, "/nope").await.status, 404);
    let http = server.http;
    server.shutdown().await;
    assert!(
        tokio::net::TcpStream::connect(http).await.is_err(),
        "the HTTP listener stops with the gRPC one"
    );

    // Not SERVING (before the first slot, or while draining) reads 503.
    let cell = CellHandle::new(common::server::tiny()).unwrap();
    let app = agdrp::server::http::router(cell, Arc::new(AtomicBool::new(false)));
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    let task = tokio::spawn(async move { axum::serve(l, app).await });
    assert_eq!(get(addr, "/readyz").await.status, 503);
    assert_eq!(get(addr, "/healthz").await.status, 200);
    task.abort();
}

#[tokio::test]
async fn metrics_move_with_traffic() {
    let (server, m) = scrape_after_traffic().await;
    assert_eq!(sample(&m, "agdrp_attached_vehicles"), 1.0);
    assert_eq!(sample(&m, "agdrp_reports_accepted_total"), 2.0);
    assert_eq!(
        sample(&m, r#"agdrp_reports_refused_total{reason="stale_seq"}"#),
        1.0
    );
    assert_eq!(
        sample(&m, r#"agdrp_reports_refused_total{reason="no_grant"}"#),
        0.0,
        "every reason is exported from the start"
    );
    assert_eq!(sample(&m, "agdrp_next_hop_duration_seconds_count"), 1.0);
    assert_eq!(
        sample(&m, r#"agdrp_next_hop_duration_seconds_bucket{le="0.1"}"#),
        1.0,
        "a debug-build next hop on a 2x3 grid takes well under 100 ms"
    );
    assert!(
        sample(
            &m,
            r#"agdrp_next_hop_duration_seconds_bucket{le="0.00005"}"#
        ) <= 1.0
    );
    assert_eq!(
        sample(&m, r#"agdrp_decisions_total{policy="aoi-aware"}"#),
        1.0
    );
    for reason in ["queue_full", "timeout", "error"] {
        let series = format!(r#"agdrp_policy_fallbacks_total{{reason="{reason}"}}"#);
        assert_eq!(sample(&m, &series), 0.0);
    }
    assert!(sample(&m, "agdrp_slot_duration_seconds_count") >= 2.0);
    assert!(sample(&m, "agdrp_slot_overruns_total") >= 0.0);
    // One vehicle, 2 RBs: round-robin grants it one RB a slot.
    assert_eq!(sample(&m, "agdrp_rb_utilisation_ratio"), 0.5);
    assert_eq!(sample(&m, "agdrp_aoi_bound_slots"), 0.0);
    assert!(sample(&m, "agdrp_mean_aoi_slots") >= 0.0);
    // The car was last reported on the first road of its route.
    let road = m
        .lines()
        .filter(|l| l.starts_with("agdrp_road_estimated_flow{"))
        .find(|l| l.ends_with(" 1"))
        .unwrap_or_else(|| panic!("no road holds the car:\n{m}"));
    let label = road.split('"').nth(1).unwrap();
    assert!(
        ["r0c0-r0c1", "r0c0-r1c0"].contains(&label),
        "the car's road is {label:?}"
    );
    let tt = sample(
        &m,
        &format!(r#"agdrp_road_estimated_travel_time_seconds{{road="{label}"}}"#),
    );
    assert!(tt > 0.0, "{tt}");
    sample(&m, &format!(r#"agdrp_road_aoi_slots{{road="{label}"}}"#));
    assert_eq!(
        m.lines()
            .filter(|l| l.starts_with("agdrp_road_aoi_slots{"))
            .count(),
        7,
        "one series per road of the 2x3 grid"
    );
    assert_eq!(
        sample(
            &m,
            r#"agdrp_grpc_requests_total{code="OK",method="Report"}"#
        ),
        2.0
    );
    assert_eq!(
        sample(
            &m,
            r#"agdrp_grpc_requests_total{code="FAILED_PRECONDITION",method="Report"}"#
        ),
        1.0
    );
    assert_eq!(
        sample(
            &m,
            r#"agdrp_grpc_requests_total{code="OK",method="NextHop"}"#
        ),
        1.0
    );
    assert!(!m.contains("car-1"), "no vehicle id in any label");
    server.shutdown().await;
}

#[tokio::test]
async fn promtool_finds_the_scrape_clean() {
    let promtool = std::env::var_os("PATH")
        .and_then(|p| {
            std::env::split_paths(&p)
                .map(|d| d.join("promtool"))
                .find(|f| f.is_file())
        })
        .unwrap_or_else(|| {
            panic!(
                "promtool is not on PATH: run scripts/install-test-deps \
                 (installs Debian's prometheus package) and run the tests again"
            )
        });
    let (server, scrape) = scrape_after_traffic().await;
    server.shutdown().await;
    let mut child = std::process::Command::new(&promtool)
        .args(["check", "metrics"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("promtool starts");
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().unwrap();
        stdin.write_all(scrape.as_bytes()).unwrap();
    }
    let out = child.wait_with_output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success() && stdout.trim().is_empty() && stderr.trim().is_empty(),
        "promtool check metrics: {}\nstdout: {stdout}\nstderr: {stderr}\nscrape:\n{scrape}",
        out.status
    );
}
