//! The dashboard in a real browser: Debian's headless Chromium, driven by
//! `scripts/dashboard-check` (playwright-core; both installed by `scripts/install-browser-deps`),
//! against the real server in-process, fed by the load generator (`agdrp::loadgen`) on the
//! `paper` scenario (4×4 grid), and on a real city with one-way streets (SUMO's DRT network).
//!
//! Checks: the page loads without console errors, page errors, failed or external requests;
//! the SVG map has every link and the BS; live frames put the vehicles on it (counter and
//! dots); the AoI toggle recolours the links. A screenshot is written to
//! `target/dashboard.png` for a person to look at.
//!
//! Without Chromium or playwright-core the test is skipped with a loud message — unless
//! `CI=true`, where it fails.

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::{run as loadgen, LoadgenConfig};
use agdrp::server::{Listeners, ServerConfig};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const VEHICLES: usize = 120;

fn missing(what: &str) {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
    let msg = format!("{what}; run scripts/install-browser-deps (or `make test-deps`)");
    if ci {
        panic!("CI=true and the dashboard browser test cannot run: {msg}");
    }
    eprintln!("\n*** SKIPPED tests/dashboard.rs: {msg} ***\n");
}

fn browser_ready() -> bool {
    let chromium = std::env::var_os("AGDRP_CHROMIUM")
        .map(PathBuf::from)
        .or_else(|| {
            ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
                .iter()
                .map(PathBuf::from)
                .find(|p| p.exists())
        });
    if chromium.is_none() {
        missing("no chromium found");
        return false;
    }
    let cache = std::env::var_os("AGDRP_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/agdrp")
        });
    if !cache
        .join("node/node_modules/playwright-core/package.json")
        .exists()
    {
        missing(&format!(
            "no playwright-core in {}",
            cache.join("node").display()
        ));
        return false;
    }
    if Command::new("node").arg("--version").output().is_err() {
        missing("no node on PATH");
        return false;
    }
    true
}

/// The dashboard's checks on `scenario` under a load generator of `vehicles` (at least half
/// of them must be shown), the screenshot at `target/{shot}`; the script's JSON.
async fn check(
    scenario: agdrp::sim::Scenario,
    vehicles: usize,
    shot: &str,
) -> Option<serde_json::Value> {
    let mut cfg = ServerConfig::new(scenario.clone());
    cfg.time_scale = 5.0;
    cfg.grant_grace_slots = 20;
    cfg.shutdown_grace = Duration::from_secs(1);
    // One load generator drives a fleet larger than the scenario's from one address.
    cfg.limits.max_vehicles_per_peer = Some(vehicles);
    let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let listeners = Listeners::bind_with_http(any, any).await.unwrap();
    let grpc = listeners.grpc_addr().unwrap();
    let http = listeners.http_addr().unwrap().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(agdrp::server::run(cfg, listeners, async {
        let _ = stopped.await;
    }));

    let mut lg = LoadgenConfig::new(format!("http://{grpc}"), scenario);
    lg.vehicles = Some(vehicles);
    lg.duration = Some(Duration::from_secs(90));
    lg.detach_at_end = true;
    let fleet = tokio::spawn(loadgen(lg));

    let shot = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("target")
        .join(shot);
    let _ = std::fs::remove_file(&shot);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/dashboard-check");
    let url = format!("http://{http}/");
    let shot_arg = shot.clone();
    let out = tokio::task::spawn_blocking(move || {
        Command::new("node")
            .arg(script)
            .arg(&url)
            .arg(&shot_arg)
            .args(["--min-vehicles", &(vehicles / 2).to_string()])
            .args(["--min-frames", "40"])
            .args(["--timeout-ms", "45000"])
            .output()
    })
    .await
    .unwrap()
    .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("dashboard-check: {stdout}");

    fleet.abort();
    let _ = stop.send(());
    tokio::time::timeout(Duration::from_secs(20), server)
        .await
        .expect("the server shuts down with the dashboard open")
        .unwrap()
        .unwrap();

    if out.status.code() == Some(2) {
        missing(&format!("the browser could not start: {stderr}"));
        return None;
    }
    let r: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("dashboard-check printed no JSON ({e}): {stdout}\n{stderr}"));
    assert!(
        out.status.success(),
        "dashboard checks failed: {}\nstderr: {stderr}",
        r["failures"]
    );
    for k in [
        "console_errors",
        "page_errors",
        "failed_requests",
        "external_requests",
    ] {
        assert_eq!(r[k].as_array().map(Vec::len), Some(0), "{k}: {}", r[k]);
    }
    assert_eq!(r["bs"], 1, "{r}");
    assert!(
        r["vehicles"].as_u64().unwrap() >= (vehicles / 2) as u64,
        "{r}"
    );
    assert!(r["dots"].as_u64().unwrap() >= (vehicles / 2) as u64, "{r}");
    assert!(r["frames"].as_u64().unwrap() >= 3, "{r}");
    assert_eq!(r["toggled"], true, "{r}");
    let png = std::fs::read(&shot).expect("a screenshot");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{} bytes",
        png.len()
    );
    eprintln!("screenshot: {}", shot.display());
    Some(r)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_the_live_cell_in_headless_chromium() {
    if !browser_ready() {
        return;
    }
    let Some(r) = check(load_scenario("paper").unwrap(), VEHICLES, "dashboard.png").await else {
        return;
    };
    // The paper grid: 4×4 intersections, 24 roads, 48 links, all two-way.
    assert_eq!(r["roads"], 48, "{r}");
    assert_eq!(r["oneway"], 0, "{r}");
    assert_eq!(r["nodes"], 16, "{r}");
    assert!(r["banned_tip"].is_null(), "the grid bans no turn: {r}");
    assert_eq!(r["mode"], "svg", "{VEHICLES} dots are drawn as SVG: {r}");
    assert_eq!(r["policy"], "aoi-aware", "{r}");
    // The incidents panel answered (no incident on `paper`: nothing drawn slowed is not
    // required, the panel must show the server's count).
    assert!(
        r["incidents_note"]
            .as_str()
            .unwrap_or("")
            .contains("slowed now"),
        "{r}"
    );
}

/// A real city (SUMO's DRT OpenStreetMap network: 363 intersections, 418 roads, 140 one-way):
/// every link drawn, the one-way ones with an arrowhead (`target/dashboard-city.png`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_draws_a_real_city_with_its_one_way_streets() {
    if !browser_ready() {
        return;
    }
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drt.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"drt\"\nseed = 2\n[network]\nfile = \"{}\"\n[fleet]\nvehicles = 60\n[radio]\nrbs = 12\n",
            sumo.home.join("tools/game/DRT/osm.net.xml").display()
        ),
    )
    .unwrap();
    let Some(r) = check(
        load_scenario(path.to_str().unwrap()).unwrap(),
        60,
        "dashboard-city.png",
    )
    .await
    else {
        return;
    };
    assert_eq!(r["roads"], 2 * 418 - 140, "{r}");
    assert_eq!(r["oneway"], 140, "{r}");
    assert_eq!(r["nodes"], 363, "{r}");
    assert_eq!(r["banned_tip"], "shown", "{r}");
}
