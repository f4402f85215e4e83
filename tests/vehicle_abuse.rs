//! Abuse of the vehicle API, as a black box against the real binary (`agdrp serve` on
//! 127.0.0.1:0 with its default limits, its stderr captured): impersonation without, with a
//! wrong and with another session's token is refused and leaves the victim's trip intact;
//! replayed and huge sequence numbers, timestamps outside the window either side, teleports and
//! bad speeds are refused naming why; a Sybil flood of 100× the fleet from another address is
//! refused past the caps while the real fleet's grants and AoI stay as without it; and no
//! session token appears in any log line.

mod common;

use agdrp::api::pb;
use agdrp::api::pb::base_station_client::BaseStationClient;
use agdrp::api::pb::report_request::Position;
use common::http::get;
use common::serve::{sample, Serve};
use common::server::{grants, next_grant, now_ms, within};
use common::vehicles::{with_token, Vehicles};
use std::time::Duration;
use tonic::transport::Channel;
use tonic::Code;

fn at(name: &str) -> Option<Position> {
    Some(Position::AtIntersection(pb::AtIntersection {
        name: name.into(),
    }))
}

fn report(id: &str, g: &pb::Grant, seq: u64, position: Option<Position>) -> pb::ReportRequest {
    pb::ReportRequest {
        vehicle_id: id.into(),
        position,
        speed_mps: 5.0,
        vehicle_time_ms: now_ms(),
        slot: g.slot,
        rb: g.rb,
        seq,
        session_token: String::new(),
    }
}

fn attach_req(id: &str) -> pb::AttachRequest {
    pb::AttachRequest {
        vehicle_id: id.into(),
        origin: "r0c0".into(),
        destination: "r1c2".into(),
    }
}

/// Every vehicle call on `id`, from `raw` with `token` (None: no credential); their codes.
async fn all_calls_as(
    raw: &mut BaseStationClient<Channel>,
    id: &str,
    token: Option<&str>,
) -> Vec<Code> {
    let g = pb::Grant {
        slot: 0,
        rb: 0,
        aoi_slots: 0,
        redirect: None,
    };
    let wrap = |m| match token {
        Some(t) => with_token(m, t),
        None => tonic::Request::new(m),
    };
    let mut codes = Vec::new();
    let r = within(raw.report(wrap_report(report(id, &g, 1, at("r0c0")), token))).await;
    codes.push(r.map(|_| ()).unwrap_err().code());
    let r = within(raw.grants(wrap(pb::GrantsRequest {
        vehicle_id: id.into(),
    })))
    .await;
    codes.push(r.map(|_| ()).unwrap_err().code());
    let hop = pb::NextHopRequest {
        vehicle_id: id.into(),
        at: "r0c0".into(),
    };
    let r = within(raw.next_hop(match token {
        Some(t) => with_token(hop, t),
        None => tonic::Request::new(hop),
    }))
    .await;
    codes.push(r.map(|_| ()).unwrap_err().code());
    let det = pb::DetachRequest {
        vehicle_id: id.into(),
    };
    let r = within(raw.detach(match token {
        Some(t) => with_token(det, t),
        None => tonic::Request::new(det),
    }))
    .await;
    codes.push(r.map(|_| ()).unwrap_err().code());
    codes
}

fn wrap_report(r: pb::ReportRequest, token: Option<&str>) -> tonic::Request<pb::ReportRequest> {
    match token {
        Some(t) => with_token(r, t),
        None => tonic::Request::new(r),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nobody_but_the_vehicle_can_report_listen_route_or_detach_for_it() {
    let server = Serve::start(None, &["--grant-grace-slots", "50"]);
    let mut owner = server.vehicles().await;
    within(owner.attach(attach_req("victim"))).await.unwrap();
    let mut stream = grants(&mut owner, "victim").await;
    let mut thief = server.vehicles().await;
    within(thief.attach(attach_req("thief"))).await.unwrap();
    let thief_token = thief.token("thief");
    let made_up = "A".repeat(43);
    assert_eq!(
        all_calls_as(&mut thief.raw, "victim", None).await,
        vec![Code::Unauthenticated; 4]
    );
    for token in [made_up.as_str(), thief_token.as_str()] {
        assert_eq!(
            all_calls_as(&mut thief.raw, "victim", Some(token)).await,
            vec![Code::PermissionDenied; 4],
            "with a token that is not the victim's"
        );
    }
    // The victim is unaffected: still attached, its own grant stream still delivers, it
    // reports on its grant, gets its next hop, and ends its trip itself.
    let v = get(server.http, "/api/v1/vehicles/victim").await;
    assert_eq!(v.status, 200, "{}", v.body);
    assert!(
        !v.body.contains(&owner.token("victim")),
        "REST never shows a token"
    );
    let g = next_grant(&mut stream).await;
    within(owner.report(report("victim", &g, 1, at("r0c0"))))
        .await
        .unwrap();
    let hop = pb::NextHopRequest {
        vehicle_id: "victim".into(),
        at: "r0c0".into(),
    };
    within(owner.next_hop(hop)).await.unwrap();
    within(owner.detach(pb::DetachRequest {
        vehicle_id: "victim".into(),
    }))
    .await
    .unwrap();
    let scrape = get(server.http, "/metrics").await.body;
    for method in ["Report", "Grants", "NextHop", "Detach"] {
        let series = |reason: &str| {
            format!(r#"agdrp_calls_refused_total{{method="{method}",reason="{reason}"}}"#)
        };
        assert_eq!(sample(&scrape, &series("missing_token")), 1.0, "{method}");
        assert_eq!(sample(&scrape, &series("wrong_token")), 2.0, "{method}");
    }
    assert_eq!(
        sample(&scrape, r#"agdrp_trips_ended_total{outcome="detached"}"#),
        1.0
    );
    assert!(!scrape.contains(&thief_token));
    let log = server.stop();
    for line in &log {
        assert!(
            !line.contains(&owner.token("victim")) && !line.contains(&thief_token),
            "a session token in the log: {line}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replays_huge_sequence_numbers_bad_clocks_teleports_and_bad_speeds_are_refused() {
    let server = Serve::start(None, &["--grant-grace-slots", "50"]);
    let mut c = server.vehicles().await;
    within(c.attach(attach_req("car"))).await.unwrap();
    let mut stream = grants(&mut c, "car").await;
    let g = next_grant(&mut stream).await;
    within(c.report(report("car", &g, 1, at("r0c0"))))
        .await
        .unwrap();
    let g = next_grant(&mut stream).await;
    let refused =
        |r: Result<tonic::Response<pb::ReportResponse>, tonic::Status>| r.expect_err("refused");
    let s = refused(within(c.report(report("car", &g, 1, at("r0c0")))).await);
    assert_eq!(s.code(), Code::FailedPrecondition);
    assert!(s.message().contains("not above"), "{}", s.message());
    let s = refused(within(c.report(report("car", &g, u64::MAX, at("r0c0")))).await);
    assert_eq!(s.code(), Code::FailedPrecondition);
    assert!(s.message().contains("more than"), "{}", s.message());
    for skew_ms in [3_600_000i64, -3_600_000] {
        let mut r = report("car", &g, 2, at("r0c0"));
        r.vehicle_time_ms += skew_ms;
        let s = refused(within(c.report(r)).await);
        assert_eq!(s.code(), Code::FailedPrecondition);
        assert!(s.message().contains("vehicle_time_ms"), "{}", s.message());
    }
    let s = refused(within(c.report(report("car", &g, 2, at("r1c2")))).await);
    assert_eq!(s.code(), Code::FailedPrecondition);
    assert!(s.message().starts_with("position"), "{}", s.message());
    for speed in [f64::NAN, -1.0, 500.0] {
        let mut r = report("car", &g, 2, at("r0c0"));
        r.speed_mps = speed;
        let s = refused(within(c.report(r)).await);
        assert_eq!(s.code(), Code::InvalidArgument, "{speed}");
        assert!(s.message().contains("speed_mps"), "{}", s.message());
    }
    // None of that spent the grant or moved the sequence: the honest next report is accepted.
    let ok = within(c.report(report("car", &g, 2, at("r0c0"))))
        .await
        .unwrap();
    assert_eq!(ok.into_inner().aoi_slots, 0);
    let scrape = get(server.http, "/metrics").await.body;
    for (reason, n) in [
        ("stale_seq", 1.0),
        ("seq_jump", 1.0),
        ("timestamp_window", 2.0),
        ("implausible_position", 1.0),
    ] {
        let series = format!(r#"agdrp_reports_refused_total{{reason="{reason}"}}"#);
        assert_eq!(sample(&scrape, &series), n, "{reason}");
    }
    server.stop();
}

/// Attaches 100× the fleet from 127.0.0.2 as fast as it can, opening each admitted fake's
/// grant stream and never reporting; returns (admitted, refused RESOURCE_EXHAUSTED, other).
async fn sybil_flood(grpc: std::net::SocketAddr, n: usize) -> (usize, usize, usize) {
    let ch = Channel::from_shared(format!("http://{grpc}"))
        .unwrap()
        .local_address(Some("127.0.0.2".parse().unwrap()))
        .connect()
        .await
        .expect("connected from 127.0.0.2");
    let mut c = Vehicles::new(BaseStationClient::new(ch));
    let (mut ok, mut exhausted, mut other) = (0, 0, 0);
    let mut keep = Vec::new();
    for i in 0..n {
        match c.attach(attach_req(&format!("sybil-{i}"))).await {
            Ok(_) => {
                ok += 1;
                if let Ok(s) = c
                    .grants(pb::GrantsRequest {
                        vehicle_id: format!("sybil-{i}"),
                    })
                    .await
                {
                    keep.push(s.into_inner());
                }
            }
            Err(s) if s.code() == Code::ResourceExhausted => exhausted += 1,
            Err(_) => other += 1,
        }
    }
    // The fakes' streams stay open (and unread) for the rest of the run.
    tokio::time::sleep(Duration::from_secs(3)).await;
    drop(keep);
    (ok, exhausted, other)
}

/// The real fleet (`tiny`'s 6 vehicles, the load generator from 127.0.0.1) driven to the end.
async fn real_fleet(grpc: std::net::SocketAddr) -> agdrp::loadgen::LoadgenReport {
    let scenario = agdrp::cli::load_scenario("tiny").unwrap();
    let mut lg = agdrp::loadgen::LoadgenConfig::new(format!("http://{grpc}"), scenario);
    lg.duration = Some(Duration::from_secs(60));
    lg.id_prefix = "real".into();
    agdrp::loadgen::run(lg).await.expect("the real fleet runs")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sybil_flood_is_refused_past_the_caps_and_the_real_fleet_keeps_its_grants_and_aoi() {
    let quiet = Serve::start(None, &[]);
    let base = real_fleet(quiet.grpc).await;
    quiet.stop();

    let server = Serve::start(None, &[]);
    let grpc = server.grpc;
    let flood = tokio::spawn(sybil_flood(grpc, 600));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let hit = real_fleet(grpc).await;
    let (admitted, exhausted, other) = flood.await.unwrap();
    let scrape = get(server.http, "/metrics").await.body;
    server.stop();

    let rate = |r: &agdrp::loadgen::LoadgenReport| {
        r.reports_accepted as f64 / (r.slots as f64 * r.vehicles as f64)
    };
    eprintln!(
        "sybil flood: {admitted} admitted, {exhausted} RESOURCE_EXHAUSTED, {other} other; \
         real fleet grants/vehicle-slot {:.4} vs {:.4} without, mean AoI {:.3} vs {:.3} slots, \
         arrived {} vs {}",
        rate(&hit),
        rate(&base),
        hit.mean_aoi_slots,
        base.mean_aoi_slots,
        hit.arrived,
        base.arrived
    );
    // tiny: 6 vehicles per address; the burst is the per-address cap, then 1 attach a second.
    assert!(admitted <= 6 + 10, "{admitted} fakes admitted");
    assert_eq!(admitted + exhausted, 600, "{other} refused otherwise");
    assert!(
        sample(
            &scrape,
            r#"agdrp_calls_refused_total{method="Attach",reason="peer_full"}"#
        ) > 0.0
    );
    assert_eq!(hit.arrived, base.arrived, "the whole real fleet arrives");
    assert_eq!(hit.errors, 0, "{:?}", hit.errors_by_status);
    // Two runs one after the other: on a loaded machine (a build beside it) the ratio went
    // down to 0.89 with the same code that gives 0.97 alone, so the bound leaves room.
    assert!(
        rate(&hit) >= 0.85 * rate(&base),
        "grant rate {} vs {}",
        rate(&hit),
        rate(&base)
    );
    assert!(
        hit.mean_aoi_slots <= base.mean_aoi_slots * 1.15 + 0.3,
        "AoI {} vs {}",
        hit.mean_aoi_slots,
        base.mean_aoi_slots
    );
}
