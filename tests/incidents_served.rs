//! Incidents served (issue #27 §5): the load generator replays a scenario's incidents in its
//! world, the server — which is told nothing of them — sees the blocked roads slow from the
//! vehicles' reports (probe estimator), lists them in `GET /api/v1/incidents`, counts them in
//! `/metrics` and marks them in the dashboard's frames.

mod common;

use common::serve::Serve;
use std::collections::HashSet;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BLOCKED: [&str; 3] = ["r0c0-r0c1", "r1c1-r1c2", "r0c1-r1c1"];

/// `tiny` with 20 CVs, 4 RBs, the probe estimator and three roads at a fifth of their capacity
/// for the whole run.
fn scenario(dir: &std::path::Path) -> std::path::PathBuf {
    let mut text = String::from(
        "name = \"tiny-incidents-served\"\nseed = 7\nmax_steps = 5000\n\
         [network]\nrows = 2\ncols = 3\n[fleet]\nvehicles = 20\n[radio]\nrbs = 4\n\
         [traffic]\nprobe_half_life_s = 30\n",
    );
    for road in BLOCKED {
        text.push_str(&format!(
            "[[incident]]\nroad = \"{road}\"\nat_s = 0\nfor_s = 100000\ncapacity_factor = 0.2\n"
        ));
    }
    let path = dir.join("incidents.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn roads_blocked_in_the_fleets_world_show_as_slowed_in_rest_metrics_and_frames() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scenario(dir.path());
    let sc = sc.to_str().unwrap();
    let serve = Serve::start(None, &["--scenario", sc, "--time-scale", "10"]);
    let mut load = Command::new(common::serve::agdrp_bin())
        .args(["loadgen", "--target", &format!("http://{}", serve.grpc)])
        .args(["--scenario", sc, "--duration", "40s", "--id-prefix", "inc"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("agdrp loadgen starts");

    let mut frames = common::http::EventStream::open(serve.http, "/api/v1/events").await;
    let began = Instant::now();
    let mut seen: HashSet<String> = HashSet::new();
    let mut view = serde_json::Value::Null;
    while began.elapsed() < Duration::from_secs(40) && seen.is_empty() {
        tokio::time::sleep(Duration::from_millis(500)).await;
        view = common::http::get_json(serve.http, "/api/v1/incidents").await;
        for s in view["slowed"].as_array().unwrap() {
            seen.insert(s["name"].as_str().unwrap().to_owned());
        }
        for c in view["recent"].as_array().unwrap() {
            seen.insert(c["name"].as_str().unwrap().to_owned());
        }
    }
    let _ = load.kill();
    let _ = load.wait();
    assert!(
        seen.iter().any(|r| BLOCKED.contains(&r.as_str())),
        "no blocked road seen slowed in 40 s: {view:#}"
    );
    assert_eq!(view["slow_factor"], 2.0);
    for s in view["slowed"].as_array().unwrap() {
        // Within the 5 s hold a slowed road's factor may already be back under the clear
        // factor; it is a number either way.
        let f = s["factor"].as_f64().unwrap();
        assert!(f.is_finite() && f > 0.0, "{s}");
        assert!(s["since_ms"].as_i64().unwrap() > 0);
    }

    let m = common::http::get(serve.http, "/metrics").await.body;
    assert!(common::serve::sample(&m, "agdrp_road_slowdowns_total") >= 1.0);
    let frame = frames.next("frame").await.expect("a frame");
    assert!(frame["slowed_roads"].is_array(), "{frame}");

    // Nothing but GET, and no query.
    let bad = common::http::get(serve.http, "/api/v1/incidents?all=1").await;
    assert_eq!(bad.status, 400);
    serve.stop();
}
