//! SUMO vehicles as the BS's clients (issue #26 §3, short form): SUMO drives a netgenerate
//! grid with randomTrips demand, the bridge (clients/sumo/agdrp_sumo.py) makes each SUMO
//! vehicle an agdrp vehicle over the real gRPC API, and every trip the bridge opened ends at
//! the BS as SUMO's `tripinfo` records it.

mod common;

use common::serve::Serve;
use std::path::Path;
use std::process::Command;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sumo_vehicles_attach_report_follow_next_hops_and_arrive_at_the_bs() {
    cosim("hop").await;
}

/// The same with the route past each next hop SUMO's fastest path (`--route-ahead sumo`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_sumos_route_ahead_the_vehicles_still_follow_the_bs_and_arrive() {
    cosim("sumo").await;
}

/// One short co-simulation under the bridge's `--route-ahead` mode `ahead`, checked.
async fn cosim(ahead: &str) {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let net = d.join("grid.net.xml");
    sumo.netgenerate(
        &net,
        &[
            "--grid",
            "--grid.number",
            "3",
            "--grid.length",
            "200",
            "--no-turnarounds.geometry",
            "false",
        ],
    );
    let trips = d.join("trips.xml");
    sumo.tool(
        d,
        "randomTrips.py",
        &[
            "-n",
            net.to_str().unwrap(),
            "-e",
            "24",
            "-p",
            "2",
            "--seed",
            "1",
            "-o",
            trips.to_str().unwrap(),
        ],
    );
    let scenario = d.join("grid.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"sumo-grid\"\nseed = 1\n[network]\nfile = \"{}\"\n[fleet]\nvehicles = 20\n[radio]\nrbs = 8\n",
            net.display()
        ),
    )
    .unwrap();
    let serve = Serve::start(
        None,
        &[
            "--scenario",
            scenario.to_str().unwrap(),
            "--time-scale",
            "2",
            "--policy",
            "travel-time",
            // The bridge is one peer for the whole SUMO fleet.
            "--max-vehicles-per-peer",
            "1000",
            "--attach-rate-per-peer",
            "1000",
        ],
    );
    let (tripinfo, stats) = (d.join("tripinfo.xml"), d.join("stats.json"));
    let vehroute = d.join("vehroute.xml");
    let bridge = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/sumo/agdrp_sumo.py");
    let target = serve.grpc.to_string();
    let args = [
        bridge.to_str().unwrap(),
        "--target",
        &target,
        "--net",
        net.to_str().unwrap(),
        "--routes",
        trips.to_str().unwrap(),
        "--tripinfo",
        tripinfo.to_str().unwrap(),
        "--end",
        "300",
        "--stats",
        stats.to_str().unwrap(),
        "--route-ahead",
        ahead,
        "--vehroute",
        vehroute.to_str().unwrap(),
    ];
    let o = tokio::task::spawn_blocking({
        let (py, home) = (sumo.python.clone(), sumo.home.clone());
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        move || {
            Command::new(py)
                .args(args)
                .env("SUMO_HOME", home)
                .output()
                .expect("run the bridge")
        }
    })
    .await
    .unwrap();
    assert!(
        o.status.success(),
        "bridge: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    eprintln!("bridge: {s}");
    let n = |k: &str| s[k].as_u64().unwrap_or_else(|| panic!("{k} in {s}"));
    assert!(n("attached") >= 10, "{s}");
    assert_eq!(
        n("arrived") + n("detached_elsewhere"),
        n("attached"),
        "every trip ended: {s}"
    );
    assert!(
        n("arrived") * 10 >= n("attached") * 9,
        "most arrive where they were going: {s}"
    );
    assert_eq!(
        n("arrived_elsewhere"),
        0,
        "none taken out short of its destination: {s}"
    );
    assert!(
        n("followed") > 0 && n("followed") * 10 >= n("next_hops") * 9,
        "{s}"
    );
    // The BS only answers turns SUMO has a connection for (banned_turns).
    assert_eq!(n("not_a_connection"), 0, "{s}");
    assert!(n("reports") > 10 * n("attached"), "{s}");
    assert!(n("reports_refused") * 20 <= n("reports"), "{s}");
    assert!(
        n("grants_missed") * 10 <= n("reports"),
        "the bridge kept up: {s}"
    );

    // The BS saw the same trips end, and holds no vehicle.
    let sum = common::http::get_json(serve.http, "/api/v1/summary").await;
    assert_eq!(sum["vehicles"], 0, "{sum}");
    assert_eq!(sum["arrived"].as_u64(), Some(n("arrived")), "{sum}");
    // SUMO's own record: a tripinfo per vehicle that arrived in SUMO, with a duration.
    let ti = std::fs::read_to_string(&tripinfo).unwrap();
    let durations: Vec<f64> = ti
        .split("<tripinfo ")
        .skip(1)
        .map(|t| {
            t.split("duration=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .parse()
                .unwrap()
        })
        .collect();
    assert!(
        durations.len() as u64 >= n("arrived"),
        "{} tripinfos, {s}",
        durations.len()
    );
    assert!(durations.iter().all(|&d| d > 0.0));
    serve.stop();
    replay_drives_the_same_routes(&sumo, d, &net, &trips, &vehroute, &tripinfo);
}

/// SUMO alone on the routes the bridge's vehicles drove (scripts/sumo_replay.py, as
/// scripts/sumo-compare replays every agdrp run): every vehicle SUMO finished under the bridge
/// finishes again, over a route of the same length.
fn replay_drives_the_same_routes(
    sumo: &common::sumo::Sumo,
    d: &Path,
    net: &Path,
    trips: &Path,
    vehroute: &Path,
    tripinfo: &Path,
) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (routes, replayed) = (d.join("replay.rou.xml"), d.join("tripinfo-replay.xml"));
    let o = Command::new(&sumo.python)
        .arg(root.join("scripts/sumo_replay.py"))
        .args([vehroute, trips, &routes])
        .output()
        .expect("run sumo_replay.py");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let args: Vec<&std::ffi::OsStr> = vec![
        "-n".as_ref(),
        net.as_os_str(),
        "-r".as_ref(),
        routes.as_os_str(),
        "--step-length".as_ref(),
        "0.1".as_ref(),
        "--tripinfo-output".as_ref(),
        replayed.as_os_str(),
        "--no-step-log".as_ref(),
        "true".as_ref(),
    ];
    sumo.bin("sumo", &args);
    let lengths = |f: &Path| -> std::collections::BTreeMap<String, f64> {
        std::fs::read_to_string(f)
            .unwrap()
            .lines()
            .filter(|l| l.trim_start().starts_with("<tripinfo "))
            .map(|l| {
                let a = common::sumo::attrs(l);
                (a["id"].clone(), a["routeLength"].parse().unwrap())
            })
            .collect()
    };
    let (bridged, again) = (lengths(tripinfo), lengths(&replayed));
    assert!(!bridged.is_empty());
    for (id, len) in &bridged {
        let l = again
            .get(id)
            .unwrap_or_else(|| panic!("vehicle {id} did not finish in the replay"));
        assert!(
            (l - len).abs() < 1.0,
            "vehicle {id}: {len} m bridged, {l} m replayed"
        );
    }
}

#[test]
fn the_bridges_own_python_tests_pass() {
    let sumo = common::sumo::sumo();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/sumo");
    let o = Command::new(&sumo.python)
        .args(["-B", "-m", "unittest", "discover", "-s"])
        .arg(&dir)
        .env("SUMO_HOME", &sumo.home)
        .output()
        .expect("run python -m unittest");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("Ran 5 tests") && err.contains("OK"), "{err}");
}

/// scripts/sumo_turns.py counts a route's turns by heading on a netgenerate grid: straight on,
/// one left turn, and a U-turn (a turn too) over three routes.
#[test]
fn turns_a_route_are_counted_by_heading() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = dir.path().join("grid.net.xml");
    sumo.netgenerate(
        &net,
        &["--grid", "--grid.number", "3", "--grid.length", "200"],
    );
    let routes = dir.path().join("routes.xml");
    std::fs::write(
        &routes,
        r#"<routes>
<vehicle id="straight" depart="0"><route edges="A0A1 A1A2"/></vehicle>
<vehicle id="turn" depart="0"><route edges="A0A1 A1B1"/></vehicle>
<vehicle id="back" depart="0"><route edges="A0A1 A1A0"/></vehicle>
</routes>"#,
    )
    .unwrap();
    let o = Command::new(&sumo.python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/sumo_turns.py"))
        .args([&net, &routes])
        .env("SUMO_HOME", &sumo.home)
        .output()
        .expect("run sumo_turns.py");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.contains("3 vehicles, 2.000 edges a route, 0.667 turns a route, 0.333 U-turns a route"),
        "{out}"
    );
}
