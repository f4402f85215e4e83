//! FCD from the server (issue #26 §4): `GET /api/v1/fcd` records a window of the live cell
//! while the load generator drives it — SUMO's schema accepts it, SUMO's traceExporter reads
//! it, and it holds the attached vehicles at their reported positions, a timestep a period.

mod common;

use common::serve::Serve;
use std::collections::BTreeSet;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_window_is_valid_fcd_of_the_vehicles_the_cell_holds() {
    let serve = Serve::start(None, &["--scenario", "tiny", "--time-scale", "10"]);
    let mut load = Command::new(common::serve::agdrp_bin())
        .args(["loadgen", "--target", &format!("http://{}", serve.grpc)])
        .args([
            "--scenario",
            "tiny",
            "--duration",
            "40s",
            "--id-prefix",
            "fcd",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("agdrp loadgen starts");
    let began = Instant::now();
    loop {
        let s = common::http::get_json(serve.http, "/api/v1/summary").await;
        if s["vehicles"].as_u64().unwrap_or(0) > 0 {
            break;
        }
        assert!(
            began.elapsed() < Duration::from_secs(20),
            "no vehicle attached: {s}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    // 5 s of model time at 10× is 0.5 s of wall time: a timestep every 0.5 s, ten in all.
    let r = common::http::get(serve.http, "/api/v1/fcd?seconds=5&period_s=0.5").await;
    let _ = load.kill();
    let _ = load.wait();
    assert_eq!(r.status, 200, "{}", r.body);
    assert!(
        r.header("content-type")
            .unwrap_or("")
            .starts_with("application/xml"),
        "{:?}",
        r.headers
    );
    let dir = tempfile::tempdir().unwrap();
    let fcd = dir.path().join("served.fcd.xml");
    std::fs::write(&fcd, &r.body).unwrap();
    let sumo = common::sumo::sumo();
    if let Some(e) = sumo.schema_errors(&fcd, "fcd_file.xsd") {
        panic!("not valid against SUMO's fcd_file.xsd: {e}\n{}", r.body);
    }

    let times: Vec<f64> = r
        .body
        .lines()
        .filter_map(|l| l.trim().strip_prefix("<timestep time=\""))
        .map(|t| t.split('"').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(times.len(), 10, "{}", r.body);
    for w in times.windows(2) {
        assert!((w[1] - w[0] - 0.5).abs() < 1e-6, "timesteps {times:?}");
    }
    let ids: BTreeSet<&str> = r
        .body
        .lines()
        .filter_map(|l| l.trim().strip_prefix("<vehicle id=\""))
        .map(|t| t.split('"').next().unwrap())
        .collect();
    assert!(!ids.is_empty(), "{}", r.body);
    assert!(ids.iter().all(|i| i.starts_with("fcd")), "{ids:?}");
    // The reported positions lie on the grid: on a link, within it, at the reported speed.
    let mut moving = 0;
    for l in r.body.lines().filter(|l| l.contains("edge=")) {
        let a = common::sumo::attrs(l);
        let pos: f64 = a["pos"].parse().unwrap();
        assert!((0.0..=433.0).contains(&pos), "{l}");
        let speed: f64 = a["speed"].parse().unwrap();
        assert!((0.0..=10.0).contains(&speed), "{l}");
        moving += usize::from(speed > 0.0);
    }
    assert!(moving > 0, "no vehicle reported a speed: {}", r.body);

    let omnet = dir.path().join("served.omnet.xml");
    sumo.tool(
        dir.path(),
        "traceExporter.py",
        &[
            "--fcd-input",
            fcd.to_str().unwrap(),
            "--omnet-output",
            omnet.to_str().unwrap(),
        ],
    );
    assert!(std::fs::read_to_string(&omnet)
        .unwrap()
        .contains("<waypoint>"));

    // A bad window is a 400 naming the parameter, and opens no recording.
    let bad = common::http::get(serve.http, "/api/v1/fcd?seconds=601").await;
    bad.problem(400, Some("seconds"));
    let bad = common::http::get(serve.http, "/api/v1/fcd?period_s=0.15").await;
    bad.problem(400, Some("period_s"));
    let bad = common::http::get(serve.http, "/api/v1/fcd?window=1").await;
    bad.problem(400, Some("window"));
    serve.stop();
}
