//! The real server in-process on 127.0.0.1:0, driven with the generated gRPC client.
//!
//! Each test starts its own server on the `tiny` scenario (2×3 grid, 2 RBs) with 100 ms slots
//! run 10× fast (10 ms of wall time per slot), talks to it over loopback, and shuts it down.
//! Every await is bounded by [`within`]; there are no fixed sleeps.

mod common;

use agdrp::api::pb;
use agdrp::api::pb::base_station_client::BaseStationClient;
use agdrp::api::pb::report_request::Position;
use agdrp::cli::load_scenario;
use common::server::{grants, next_grant, now_ms, within, Server};
use common::vehicles::Vehicles;
use std::net::SocketAddr;
use std::time::Duration;
use tonic::transport::Channel;
use tonic::{Code, Status};

/// Bound of the blocking waits of the `agdrp serve` process test.
const LIMIT: Duration = Duration::from_secs(10);

impl Server {
    async fn start() -> Server {
        Server::start_with(common::server::tiny()).await
    }
}

async fn attach(c: &mut Vehicles, id: &str, from: &str, to: &str) -> Status {
    match within(c.attach(pb::AttachRequest {
        vehicle_id: id.into(),
        origin: from.into(),
        destination: to.into(),
    }))
    .await
    {
        Ok(_) => Status::ok(""),
        Err(s) => s,
    }
}

fn at(name: &str) -> Option<Position> {
    Some(Position::AtIntersection(pb::AtIntersection {
        name: name.into(),
    }))
}

fn report(id: &str, g: &pb::Grant, seq: u64, position: Option<Position>) -> pb::ReportRequest {
    pb::ReportRequest {
        vehicle_id: id.into(),
        position,
        speed_mps: 10.0,
        vehicle_time_ms: now_ms(),
        slot: g.slot,
        rb: g.rb,
        session_token: String::new(),
        seq,
    }
}

async fn send(c: &mut Vehicles, r: pb::ReportRequest) -> Result<pb::ReportResponse, Status> {
    within(c.report(r)).await.map(|r| r.into_inner())
}

async fn hop(c: &mut Vehicles, id: &str, at: &str) -> Result<pb::NextHopResponse, Status> {
    within(c.next_hop(pb::NextHopRequest {
        vehicle_id: id.into(),
        at: at.into(),
    }))
    .await
    .map(|r| r.into_inner())
}

fn assert_code(s: &Status, code: Code, needle: &str) {
    assert_eq!(s.code(), code, "{s:?}");
    assert!(s.message().contains(needle), "{needle:?} not in {s:?}");
}

#[tokio::test]
async fn a_vehicle_attaches_reports_on_its_grant_gets_a_next_hop_and_detaches() {
    let server = Server::start().await;
    let mut c = server.client().await;
    let ok = attach(&mut c, "car-1", "r0c0", "r1c2").await;
    assert_eq!(ok.code(), Code::Ok, "{ok:?}");
    let mut stream = grants(&mut c, "car-1").await;
    let g = next_grant(&mut stream).await;
    assert!(
        g.aoi_slots >= 5,
        "initial AoI is the scenario's 5 slots: {g:?}"
    );
    let r = send(&mut c, report("car-1", &g, 1, at("r0c0")))
        .await
        .unwrap();
    assert!(r.accepted && !r.arrived);
    assert_eq!(r.aoi_slots, 0, "an accepted report resets AoI");
    // A later grant carries the fresh age (the stream may still hold older ones).
    loop {
        let g2 = next_grant(&mut stream).await;
        if g2.aoi_slots < 5 {
            assert!(g2.slot > g.slot);
            break;
        }
    }
    let h = hop(&mut c, "car-1", "r0c0").await.unwrap();
    assert!(
        ["r0c1", "r1c0"].contains(&h.next_intersection.as_str()),
        "{h:?}"
    );
    assert_eq!(h.link, format!("r0c0->{}", h.next_intersection));
    assert_eq!(h.policy, "aoi-aware");
    assert!(h.estimated_link_travel_time_s > 0.0 && h.uncertainty_s >= 0.0);
    assert!(h.estimated_remaining_travel_time_s > 0.0, "{h:?}");
    within(c.detach(pb::DetachRequest {
        vehicle_id: "car-1".into(),
    }))
    .await
    .unwrap();
    // The stream ends after the grants it already holds (at most its buffer of 64).
    let mut left = 0;
    while within(stream.message()).await.unwrap().is_some() {
        left += 1;
        assert!(left <= 64, "the grant stream did not end on detach");
    }
    let s = hop(&mut c, "car-1", "r0c0").await.unwrap_err();
    assert_code(&s, Code::NotFound, "car-1");
    server.shutdown().await;
}

#[tokio::test]
async fn a_report_at_the_destination_is_an_arrival_that_detaches_the_vehicle() {
    let server = Server::start().await;
    let mut c = server.client().await;
    attach(&mut c, "car-2", "r0c0", "r0c1").await;
    let mut stream = grants(&mut c, "car-2").await;
    let g = next_grant(&mut stream).await;
    let r = send(&mut c, report("car-2", &g, 1, at("r0c1")))
        .await
        .unwrap();
    assert!(r.accepted && r.arrived, "{r:?}");
    let s = hop(&mut c, "car-2", "r0c1").await.unwrap_err();
    assert_code(&s, Code::NotFound, "car-2");
    server.shutdown().await;
}

#[tokio::test]
async fn bad_attaches_are_refused_with_the_field_named() {
    let server = Server::start().await;
    let mut c = server.client().await;
    let s = attach(&mut c, "a", "nowhere", "r0c1").await;
    assert_code(&s, Code::InvalidArgument, "origin");
    let s = attach(&mut c, "a", "r0c0", "r9c9").await;
    assert_code(&s, Code::InvalidArgument, "destination");
    let s = attach(&mut c, "a", "r0c0", "r0c0").await;
    assert_code(&s, Code::InvalidArgument, "destination");
    let s = attach(&mut c, "", "r0c0", "r0c1").await;
    assert_code(&s, Code::InvalidArgument, "vehicle_id");
    assert_eq!(attach(&mut c, "a", "r0c0", "r0c1").await.code(), Code::Ok);
    let s = attach(&mut c, "a", "r0c0", "r0c2").await;
    assert_code(&s, Code::AlreadyExists, "\"a\"");
    server.shutdown().await;
}

#[tokio::test]
async fn an_oversized_request_is_refused_and_changes_nothing() {
    let server = Server::start().await;
    let mut c = server.client().await;
    let huge = "x".repeat(100 * 1024);
    let s = attach(&mut c, &huge, "r0c0", "r0c1").await;
    assert_code(&s, Code::OutOfRange, "too large");
    let s = attach(&mut c, &"y".repeat(200), "r0c0", "r0c1").await;
    assert_code(&s, Code::InvalidArgument, "vehicle_id");
    assert_eq!(attach(&mut c, "ok", "r0c0", "r0c1").await.code(), Code::Ok);
    server.shutdown().await;
}

#[tokio::test]
async fn calls_with_a_token_for_an_unknown_vehicle_are_not_found() {
    let server = Server::start().await;
    let mut c = server.client().await;
    // A well-formed credential, but no such vehicle: NOT_FOUND (without one: UNAUTHENTICATED).
    c.set_token("ghost", "some-token");
    let g = pb::Grant::default();
    let s = send(&mut c, report("ghost", &g, 1, at("r0c0")))
        .await
        .unwrap_err();
    assert_code(&s, Code::NotFound, "ghost");
    assert_code(
        &hop(&mut c, "ghost", "r0c0").await.unwrap_err(),
        Code::NotFound,
        "ghost",
    );
    let s = within(c.grants(pb::GrantsRequest {
        vehicle_id: "ghost".into(),
    }))
    .await
    .unwrap_err();
    assert_code(&s, Code::NotFound, "ghost");
    let s = within(c.detach(pb::DetachRequest {
        vehicle_id: "ghost".into(),
    }))
    .await
    .unwrap_err();
    assert_code(&s, Code::NotFound, "ghost");
    server.shutdown().await;
}

#[tokio::test]
async fn refused_reports_say_why_and_leave_the_aoi_growing() {
    let server = Server::start().await;
    let mut c = server.client().await;
    attach(&mut c, "car-3", "r0c0", "r1c2").await;
    let mut stream = grants(&mut c, "car-3").await;
    let g = next_grant(&mut stream).await;

    let nan = Some(Position::OnLink(pb::OnLink {
        link_id: "r0c0->r0c1".into(),
        offset_m: f64::NAN,
    }));
    let s = send(&mut c, report("car-3", &g, 1, nan)).await.unwrap_err();
    assert_code(&s, Code::InvalidArgument, "position.on_link.offset_m");
    let off_road = Some(Position::OnLink(pb::OnLink {
        link_id: "r0c0->r1c2".into(),
        offset_m: 1.0,
    }));
    let s = send(&mut c, report("car-3", &g, 1, off_road))
        .await
        .unwrap_err();
    assert_code(&s, Code::InvalidArgument, "position.on_link.link_id");

    let mut wrong_rb = report("car-3", &g, 1, at("r0c0"));
    wrong_rb.rb = 1 - g.rb; // tiny has 2 RBs and one vehicle: the other RB is nobody's
    let s = send(&mut c, wrong_rb).await.unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "not granted");
    let mut stale = report("car-3", &g, 1, at("r0c0"));
    stale.vehicle_time_ms -= 3_600_000;
    let s = send(&mut c, stale).await.unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "vehicle_time_ms");
    let mut future = report("car-3", &g, 1, at("r0c0"));
    future.slot = g.slot + 1_000_000;
    let s = send(&mut c, future).await.unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "has not started");

    // No refusal reset the AoI: it grew by exactly the slots that passed.
    let later = next_grant(&mut stream).await;
    assert_eq!(
        later.aoi_slots,
        g.aoi_slots + (later.slot - g.slot),
        "{g:?} {later:?}"
    );

    let ok = send(&mut c, report("car-3", &later, 5, at("r0c0")))
        .await
        .unwrap();
    assert_eq!(ok.aoi_slots, 0);
    let s = send(&mut c, report("car-3", &later, 5, at("r0c0")))
        .await
        .unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "sequence number 5");
    let s = send(&mut c, report("car-3", &later, 4, at("r0c0")))
        .await
        .unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "sequence number 4");
    let s = send(&mut c, report("car-3", &later, 6, at("r0c0")))
        .await
        .unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "already reported on");
    server.shutdown().await;
}

#[tokio::test]
async fn a_next_hop_from_a_vehicle_not_at_that_intersection_is_a_failed_precondition() {
    let server = Server::start().await;
    let mut c = server.client().await;
    attach(&mut c, "car-4", "r0c0", "r1c2").await;
    let s = hop(&mut c, "car-4", "r0c1").await.unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "not at intersection \"r0c1\"");
    let s = hop(&mut c, "car-4", "nowhere").await.unwrap_err();
    assert_code(&s, Code::InvalidArgument, "`at`");
    let mut stream = grants(&mut c, "car-4").await;
    let g = next_grant(&mut stream).await;
    let on_link = Some(Position::OnLink(pb::OnLink {
        link_id: "r0c0->r0c1".into(),
        offset_m: 100.0,
    }));
    send(&mut c, report("car-4", &g, 1, on_link)).await.unwrap();
    let s = hop(&mut c, "car-4", "r0c0").await.unwrap_err();
    assert_code(&s, Code::FailedPrecondition, "on link \"r0c0->r0c1\"");
    server.shutdown().await;
}

#[tokio::test]
async fn a_fleet_reports_on_one_client_stream_and_gets_the_counts_back() {
    let server = Server::start().await;
    let mut c = server.client().await;
    attach(&mut c, "f1", "r0c0", "r1c2").await;
    let mut stream = grants(&mut c, "f1").await;
    let g = next_grant(&mut stream).await;
    let mut bad = report("f1", &g, 2, at("r0c0"));
    bad.rb = 1 - g.rb;
    let msgs = vec![
        report("f1", &g, 1, at("r0c0")),
        bad,
        report("ghost", &g, 1, None),
    ];
    let r = within(c.report_stream(msgs)).await.unwrap().into_inner();
    assert_eq!((r.accepted, r.refused), (1, 2));
    server.shutdown().await;
}

#[tokio::test]
async fn health_goes_serving_and_reflection_lists_the_services() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::{health_client::HealthClient, HealthCheckRequest};
    let server = Server::start().await;
    let ch = within(Channel::from_shared(server.url()).unwrap().connect())
        .await
        .unwrap();
    let mut health = HealthClient::new(ch.clone());
    let req = || HealthCheckRequest {
        service: "agdrp.v1.BaseStation".into(),
    };
    let mut watch = within(health.watch(req())).await.unwrap().into_inner();
    loop {
        let s = within(watch.message()).await.unwrap().unwrap();
        if s.status == ServingStatus::Serving as i32 {
            break;
        }
        assert_eq!(s.status, ServingStatus::NotServing as i32);
    }

    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    let mut refl = ServerReflectionClient::new(ch);
    let ask = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut answers = within(refl.server_reflection_info(tokio_stream::iter(vec![ask])))
        .await
        .unwrap()
        .into_inner();
    let a = within(answers.message()).await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = a.message_response else {
        panic!("{a:?}")
    };
    let names: Vec<_> = list.service.iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&"agdrp.v1.BaseStation"), "{names:?}");
    assert!(names.contains(&"grpc.health.v1.Health"), "{names:?}");

    // Shutdown: health turns NOT_SERVING first, then the server stops within its grace.
    let mut server = server;
    server.begin_shutdown();
    let s = within(watch.message()).await.unwrap().unwrap();
    assert_eq!(s.status, ServingStatus::NotServing as i32);
    server.shutdown().await;
}

#[tokio::test]
async fn graceful_shutdown_ends_the_grant_streams_and_completes() {
    let server = Server::start().await;
    let mut c = server.client().await;
    attach(&mut c, "car-5", "r0c0", "r1c2").await;
    let mut stream = grants(&mut c, "car-5").await;
    next_grant(&mut stream).await;
    server.shutdown().await;
    // The stream ends (or the connection closes) instead of hanging.
    while let Ok(Some(_)) = within(stream.message()).await {}
}

#[test]
fn agdrp_serve_logs_its_bound_address_serves_and_exits_zero_on_sigterm() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(["serve", "--scenario", "tiny", "--grpc", "127.0.0.1:0"])
        .args(["--database", "none"])
        .args(["--time-scale", "10"])
        .env("AGDRP_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut addr = None;
    let mut serving = false;
    while addr.is_none() || !serving {
        let line = rx.recv_timeout(LIMIT).expect("no log line within 10 s");
        if let Some(rest) = line.split("grpc=").nth(1) {
            addr = rest.split_whitespace().next().map(str::to_owned);
        }
        serving |= line.contains("serving");
    }
    let addr: SocketAddr = addr.unwrap().parse().unwrap();
    assert_ne!(addr.port(), 0);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut c = Vehicles::new(
            within(BaseStationClient::connect(format!("http://{addr}")))
                .await
                .unwrap(),
        );
        assert_eq!(attach(&mut c, "cli", "r0c0", "r1c2").await.code(), Code::Ok);
    });
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let deadline = std::time::Instant::now() + LIMIT;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "serve did not exit on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    assert!(out.is_empty(), "serve printed on stdout: {out}");
}

#[tokio::test]
async fn a_report_by_coordinates_is_matched_to_the_road_and_off_road_points_are_refused() {
    let server = Server::start().await;
    let net = load_scenario("tiny").unwrap().build_network().unwrap();
    let (a, b) = (
        net.intersection(net.intersection_by_name("r0c0").unwrap()),
        net.intersection(net.intersection_by_name("r0c1").unwrap()),
    );
    let point = |f: f64, off: f64| {
        Some(Position::Coordinates(pb::Coordinates {
            x_m: a.x_m + f * (b.x_m - a.x_m),
            y_m: a.y_m + f * (b.y_m - a.y_m) + off,
        }))
    };
    let mut c = server.client().await;
    attach(&mut c, "gnss-1", "r0c0", "r1c2").await;
    let mut stream = grants(&mut c, "gnss-1").await;
    // 40% along r0c0–r0c1, 3 m beside the road: on r0c0->r0c1 (it stood at r0c0).
    let g = next_grant(&mut stream).await;
    let ok = send(&mut c, report("gnss-1", &g, 1, point(0.4, 3.0)))
        .await
        .unwrap();
    assert_eq!(ok.aoi_slots, 0);
    // So the BS believes it reaches r0c1 next: a next hop there is answered.
    let h = hop(&mut c, "gnss-1", "r0c1").await.unwrap();
    assert!(!h.next_intersection.is_empty(), "{h:?}");
    // A point in the middle of a block is off the network; NaN names its field.
    let g = next_grant(&mut stream).await;
    let s = send(&mut c, report("gnss-1", &g, 2, point(0.5, 120.0)))
        .await
        .unwrap_err();
    assert_code(&s, Code::InvalidArgument, "position.coordinates");
    assert!(s.message().contains("off the road network"), "{s:?}");
    let nan = Some(Position::Coordinates(pb::Coordinates {
        x_m: f64::NAN,
        y_m: 0.0,
    }));
    let s = send(&mut c, report("gnss-1", &g, 2, nan))
        .await
        .unwrap_err();
    assert_code(&s, Code::InvalidArgument, "position.coordinates.x_m");
    server.shutdown().await;
}
