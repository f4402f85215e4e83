//! Restart without stranding vehicles: `agdrp serve` stopped under `agdrp loadgen --resume`
//! (SIGKILL, and a graceful SIGTERM as in a rolling restart) and started again on the same
//! port and database; the fleet resumes its trips from where each vehicle stands.
//!
//! Checked: every vehicle arrives, the server confirming each arrival once; the database holds
//! exactly one trip per vehicle, arrived, none interrupted; the restarted server refused no
//! resume. And the refusals: an unknown session or a wrong token changes nothing.

mod common;

use agdrp::api::pb;
use agdrp::store::{Store, TripOutcome};
use common::serve::Serve;
use std::collections::HashSet;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const FLEET: usize = 20;

fn args<'a>(grpc: &'a str, url: &'a str) -> Vec<&'a str> {
    vec!["--grpc", grpc, "--database", url, "--time-scale", "25"]
        .into_iter()
        .chain(common::serve::OPEN_LIMITS)
        .collect()
}

async fn across_a_restart(kill: bool) {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}/agdrp.db", dir.path().display());
    let grpc = format!("127.0.0.1:{}", common::serve::free_port());
    let serve = Serve::start(None, &args(&grpc, &url));
    let load = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args([
            "loadgen",
            "--target",
            &format!("http://{grpc}"),
            "--resume",
            "--json",
        ])
        .args([
            "--scenario",
            "tiny",
            "--vehicles",
            &FLEET.to_string(),
            "--id-prefix",
            "rs",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("agdrp loadgen starts");
    // Mid-trip: the fleet attached (the attach burst is not what is tested) and driving.
    let attached = Instant::now();
    loop {
        let m = common::http::get(serve.http, "/metrics").await.body;
        if common::serve::sample(&m, "agdrp_attached_vehicles") >= FLEET as f64 {
            break;
        }
        assert!(
            attached.elapsed() < Duration::from_secs(30),
            "the fleet never attached"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    std::thread::sleep(Duration::from_millis(700));
    if kill {
        serve.kill();
    } else {
        serve.stop();
    }
    std::thread::sleep(Duration::from_millis(300));
    let again = Serve::start(None, &args(&grpc, &url));
    let began = Instant::now();
    let out = load.wait_with_output().unwrap();
    assert!(began.elapsed() < Duration::from_secs(120));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "loadgen's JSON ({e}): {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let log = again.stop();
    assert_eq!(report["reconnects"], 1, "{report:#}");
    assert_eq!(report["resume_refused"], 0, "{report:#}");
    assert!(report["resumed"].as_u64().unwrap() > 0, "{report:#}");
    assert_eq!(
        report["server_arrived"], FLEET,
        "every vehicle arrives: {report:#}"
    );
    assert!(log
        .iter()
        .any(|l| l.contains("trips the last run left open may be resumed")));
    let store = Store::open(&url).await.unwrap();
    let trips = common::db::all_trips(&store).await;
    let vehicles: HashSet<_> = trips.iter().map(|t| t.vehicle_id.clone()).collect();
    assert_eq!(trips.len(), FLEET, "one trip per vehicle: {trips:#?}");
    assert_eq!(vehicles.len(), FLEET);
    for t in &trips {
        assert_eq!(t.outcome, Some(TripOutcome::Arrived), "{t:?}");
        assert!(
            t.hops > 0 && t.travel_time_s.is_some_and(|s| s > 0.0),
            "{t:?}"
        );
    }
    println!(
        "restart ({}): {} resumed, {} arrived, trips {:?}",
        if kill { "SIGKILL" } else { "SIGTERM" },
        report["resumed"],
        report["server_arrived"],
        trips
            .iter()
            .map(|t| (t.hops, t.travel_time_s))
            .collect::<Vec<_>>()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_rides_out_a_sigkill_and_every_vehicle_arrives_once() {
    across_a_restart(true).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_rides_out_a_rolling_restart_and_every_vehicle_arrives_once() {
    across_a_restart(false).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_resume_of_an_unknown_session_or_with_a_wrong_token_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}/agdrp.db", dir.path().display());
    let grpc = format!("127.0.0.1:{}", common::serve::free_port());
    let serve = Serve::start(None, &args(&grpc, &url));
    let mut v = serve.vehicles().await;
    let a = v
        .attach(pb::AttachRequest {
            vehicle_id: "car".into(),
            origin: "r0c0".into(),
            destination: "r1c2".into(),
        })
        .await
        .unwrap()
        .into_inner();
    serve.stop();
    let serve = Serve::start(None, &args(&grpc, &url));
    let mut v2 = serve.vehicles().await;
    let resume = |session: &str| pb::ResumeRequest {
        vehicle_id: "car".into(),
        session_id: session.into(),
        position: Some(pb::resume_request::Position::AtIntersection(
            pb::AtIntersection {
                name: "r0c0".into(),
            },
        )),
        handover_token: String::new(),
    };
    let call = |v: &mut common::vehicles::Vehicles, r, token: &str| {
        let req = common::vehicles::with_token(r, token);
        let mut raw = v.raw.clone();
        async move { raw.resume(req).await }
    };
    let e = v2
        .raw
        .resume(tonic::Request::new(resume(&a.session_id)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e:?}");
    let e = call(&mut v2, resume(&a.session_id), "not-the-token")
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::PermissionDenied, "{e:?}");
    let e = call(&mut v2, resume("no-such-session"), &a.session_token)
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound, "{e:?}");
    assert!(e.message().contains("attach anew"), "{e:?}");
    // None of those took the session: the right token still resumes it, once.
    let r = call(&mut v2, resume(&a.session_id), &a.session_token)
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.session_id, a.session_id);
    let e = call(&mut v2, resume(&a.session_id), &a.session_token)
        .await
        .unwrap_err();
    assert_eq!(
        e.code(),
        tonic::Code::NotFound,
        "a session resumes once: {e:?}"
    );
    // The resumed trip is the vehicle's: its token works on its calls again.
    v2.set_token("car", &a.session_token);
    v2.next_hop(pb::NextHopRequest {
        vehicle_id: "car".into(),
        at: "r0c0".into(),
    })
    .await
    .expect("the resumed vehicle is routed");
    let log = serve.stop();
    assert!(
        !log.iter().any(|l| l.contains(&a.session_token)),
        "no token in the log"
    );
}
