//! Vehicles handed over between the cells of a city (docs/CLUSTER.md "Handover"): two real
//! `agdrp serve --cell` processes on a real `nats-server`, sharing one database, and the load
//! generator driving a fleet across the border between them, following the redirects.

mod common;

use agdrp::api::pb;
use agdrp::cli::load_scenario;
use agdrp::model::cells::CellPlan;
use common::city::{
    all_alive, cell, cell_with, drive, handovers, handovers_reach, trips_and_segments,
};
use common::http::{get, get_json};
use common::nats::Nats;
use common::serve::sample;
use common::serve::Serve;
use common::server::{grants, within};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Reads `s` until its Redirect (the stream's last message), bounded.
async fn redirect_on(s: &mut tonic::Streaming<pb::Grant>) -> pb::Redirect {
    within(async {
        loop {
            let g = s.message().await.expect("a healthy stream");
            match g {
                Some(pb::Grant {
                    redirect: Some(r), ..
                }) => return r,
                Some(_) => continue,
                None => panic!("the grants stream ended without a redirect"),
            }
        }
    })
    .await
}

/// `paper` in `plan` (`n` cells) on one NATS and one SQLite file, 40 vehicles driven across it
/// to the end: every vehicle arrives, every redirect is followed and taken, one trip row per
/// vehicle with a chain of segments that ends at the cell its row names.
async fn crossing(plan: &str, n: u32) {
    let nats = Nats::start();
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/city.db", dir.path().display());
    let cells: Vec<Serve> = (0..n).map(|i| cell(&nats, i, plan, &db)).collect();
    let refs: Vec<&Serve> = cells.iter().collect();
    all_alive(&refs).await;
    let report = drive(&refs, plan, 40).await;
    eprintln!("{}", report.render());
    assert_eq!(report.arrived, 40, "{}", report.render());
    assert_eq!(report.server_arrived, 40, "{}", report.render());
    assert!(
        report.handovers > 0,
        "no vehicle crossed: {}",
        report.render()
    );
    assert_eq!(report.handovers_failed, 0, "{}", report.render());
    let errors = &report.errors_by_status.0;
    assert!(
        !errors.keys().any(|k| k.starts_with("NextHop")),
        "{}",
        report.render()
    );
    let mut scrapes = Vec::new();
    for c in &cells {
        scrapes.push(get(c.http, "/metrics").await.body);
    }
    let total = |direction, outcome| -> f64 {
        scrapes
            .iter()
            .map(|m| handovers(m, direction, outcome))
            .sum()
    };
    let n_ho = report.handovers as f64;
    assert_eq!(
        total("out", "ok"),
        n_ho,
        "every redirect followed was let go"
    );
    assert_eq!(total("in", "ok"), n_ho, "and taken");
    for m in &scrapes {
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
    // The summaries count them, and every other cell's heartbeat tells its count to cell 0.
    let mut counts = Vec::new();
    for c in &cells {
        let t = get_json(c.http, "/api/v1/summary").await["trips"].clone();
        counts.push((
            t["handed_in"].as_u64().unwrap(),
            t["handed_out"].as_u64().unwrap(),
        ));
    }
    assert_eq!(counts.iter().map(|c| c.0).sum::<u64>(), report.handovers);
    assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), report.handovers);
    let end = Instant::now() + Duration::from_secs(5);
    for (k, own) in counts.iter().enumerate().skip(1) {
        while get_json(cells[0].http, "/api/v1/cells").await["cells"][k]["handovers"].as_u64()
            != Some(own.0 + own.1)
        {
            assert!(
                Instant::now() < end,
                "cell {k}'s count never reached cell 0"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    for c in cells.into_iter().rev() {
        c.stop();
    }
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_crossing_two_cells_is_handed_over_and_keeps_one_trip_per_vehicle() {
    crossing("1x2", 2).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_crossing_four_cells_is_handed_over_and_keeps_one_trip_per_vehicle() {
    crossing("2x2", 4).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_handover_nobody_takes_times_out_and_the_source_serves_the_vehicle_again() {
    let nats = Nats::start();
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}/city.db", dir.path().display());
    let slow = ["--handover-timeout-ms", "600"];
    let c0 = cell_with(&nats, 0, "1x2", &db, &slow);
    let c1 = cell_with(&nats, 1, "1x2", &db, &slow);
    all_alive(&[&c0, &c1]).await;
    // r0c2 is cell 0's (its road west is a tie, to the lower id); every road on to r0c3 is
    // cell 1's: the first hop is a handover.
    let mut v0 = c0.vehicles().await;
    let a = within(v0.attach(pb::AttachRequest {
        vehicle_id: "edge".into(),
        origin: "r0c2".into(),
        destination: "r0c3".into(),
    }))
    .await
    .expect("attached at cell 0")
    .into_inner();
    let mut g = grants(&mut v0, "edge").await;
    let hop = |at: &str| pb::NextHopRequest {
        vehicle_id: "edge".into(),
        at: at.into(),
    };
    let first = within(v0.next_hop(hop("r0c2")))
        .await
        .expect("the first hop is answered")
        .into_inner();
    let r = redirect_on(&mut g).await;
    assert_eq!(r.cell, 1, "{r:?}");
    assert_eq!(r.grpc_address, c1.grpc.to_string(), "{r:?}");
    assert_eq!(r.session_id, a.session_id);
    assert_eq!(r.timeout_ms, 600);
    // Handing: the source answers the vehicle's calls FAILED_PRECONDITION, naming the target.
    let busy = within(v0.next_hop(hop(&first.next_intersection)))
        .await
        .expect_err("handing over");
    assert_eq!(busy.code(), tonic::Code::FailedPrecondition, "{busy:?}");
    assert!(busy.message().contains("cell 1"), "{busy:?}");
    // A wrong handover token is denied and takes nothing.
    let mut v1 = c1.vehicles().await;
    v1.set_token("edge", &v0.token("edge"));
    let resume = |handover_token: &str| pb::ResumeRequest {
        vehicle_id: "edge".into(),
        session_id: a.session_id.clone(),
        position: Some(pb::resume_request::Position::AtIntersection(
            pb::AtIntersection {
                name: "r0c2".into(),
            },
        )),
        handover_token: handover_token.into(),
    };
    let wrong = within(v1.resume(resume("not-the-token")))
        .await
        .expect_err("a wrong handover token");
    assert_eq!(wrong.code(), tonic::Code::PermissionDenied, "{wrong:?}");
    // Nobody takes it: past the timeout the source takes it back and serves it again.
    handovers_reach(&c0, "out", "timeout", 1.0).await;
    let late = within(v1.resume(resume(&r.handover_token)))
        .await
        .expect_err("a Resume past the timeout");
    assert_eq!(late.code(), tonic::Code::FailedPrecondition, "{late:?}");
    assert!(late.message().contains("timed out"), "{late:?}");
    let _g = grants(&mut v0, "edge").await;
    let again = within(v0.next_hop(hop(&first.next_intersection))).await;
    assert!(again.is_ok(), "served again at cell 0: {again:?}");
    let (m0, m1) = (
        get(c0.http, "/metrics").await.body,
        get(c1.http, "/metrics").await.body,
    );
    assert_eq!(handovers(&m0, "out", "ok"), 0.0);
    assert_eq!(handovers(&m1, "in", "ok"), 0.0);
    assert_eq!(handovers(&m1, "in", "refused"), 2.0, "wrong token, late");
    assert_eq!(sample(&m1, "agdrp_attached_vehicles"), 0.0);
    c1.stop();
    c0.stop();
}

#[test]
fn the_paper_grid_in_two_cells_puts_roads_on_both_sides() {
    // The premise of the crossing test: the 1x2 plan splits `paper` so that routes cross.
    let net = load_scenario("paper").unwrap().build_network().unwrap();
    let plan: CellPlan = agdrp::cli::cells::load_cells("1x2", &net, 100).unwrap();
    let counts = plan.road_counts();
    assert!(counts.iter().all(|&n| n > 0), "{counts:?}");
}
