//! A real city served (issue #26 §2): the server plays the BS on the OpenStreetMap network SUMO
//! ships (`tools/game/DRT/osm.net.xml`: 363 intersections, 418 roads of which 140 one-way,
//! junctions with two roads in one compass direction) and the load generator's fleet, driven
//! through the real API, arrives; the network view shows the one-way streets as one link and
//! lists the turns the city bans.

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::LoadgenConfig;
use common::server::Server;
use std::time::Duration;

/// SUMO's DRT city as a 20-CV scenario in `dir`.
fn drt(dir: &std::path::Path) -> agdrp::sim::Scenario {
    let sumo = common::sumo::sumo();
    let net = sumo.home.join("tools/game/DRT/osm.net.xml");
    let path = dir.join("drt.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"drt\"\nseed = 5\n[network]\nfile = \"{}\"\n[fleet]\nvehicles = 20\n[radio]\nrbs = 6\n",
            net.display()
        ),
    )
    .unwrap();
    load_scenario(path.to_str().unwrap()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_arrives_through_the_server_on_a_real_city_with_one_way_streets() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = drt(dir.path());
    let mut cfg = common::server::tiny();
    cfg.scenario = scenario.clone();
    cfg.time_scale = 20.0;
    let server = Server::start_with(cfg).await;

    let view = common::http::get_json(server.http, "/api/v1/network").await;
    let links = view["links"].as_array().unwrap();
    let mut per_road = std::collections::HashMap::new();
    for l in links {
        *per_road
            .entry(l["road"].as_str().unwrap().to_owned())
            .or_insert(0) += 1;
    }
    let one_way = per_road.values().filter(|&&n| n == 1).count();
    assert_eq!(per_road.len(), 418, "roads");
    assert_eq!(one_way, 140, "one-way roads");
    assert_eq!(links.len(), 2 * 418 - 140);
    // The city's banned turns (SUMO junctions without that connection), each at a junction.
    let banned = view["banned_turns"].as_array().unwrap();
    assert_eq!(banned.len(), 16, "banned turns");
    for t in banned {
        let (from, to) = (
            &links[t["from"].as_u64().unwrap() as usize],
            &links[t["to"].as_u64().unwrap() as usize],
        );
        assert_eq!(
            from["to"], to["from"],
            "a banned turn {t} joins two links at one junction"
        );
    }

    let mut lg = LoadgenConfig::new(server.url(), scenario);
    lg.duration = Some(Duration::from_secs(90));
    let r = tokio::time::timeout(Duration::from_secs(120), agdrp::loadgen::run(lg))
        .await
        .expect("loadgen finished within 120 s")
        .unwrap();
    server.shutdown().await;
    assert_eq!(r.arrived, 20, "{r:#?}");
    assert_eq!(r.errors, 0, "{:?}", r.errors_by_status);
    assert!(r.next_hop_requests >= 20, "{r:#?}");
}

/// The shipped per-link policy serves the city (issue #26 §1): a junction with two roads in one
/// compass direction, one-way streets and banned turns, and every hop is the policy's own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_shipped_per_link_policy_routes_the_fleet_home_through_the_server_on_a_real_city() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = drt(dir.path());
    let mut cfg = common::server::tiny();
    cfg.scenario = scenario.clone();
    cfg.time_scale = 20.0;
    cfg.policy = Some(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("policies/sac-agdrp-per-link-paper.safetensors"),
    );
    let server = Server::start_with(cfg).await;
    let mut lg = LoadgenConfig::new(server.url(), scenario);
    lg.duration = Some(Duration::from_secs(90));
    let r = tokio::time::timeout(Duration::from_secs(120), agdrp::loadgen::run(lg))
        .await
        .expect("loadgen finished within 120 s")
        .unwrap();
    let scrape = server.cell.render_metrics();
    server.shutdown().await;
    assert_eq!(r.arrived, 20, "{r:#?}");
    assert_eq!(r.errors, 0, "{:?}", r.errors_by_status);
    let count = |prefix: &str| -> f64 {
        scrape
            .lines()
            .filter(|l| l.starts_with(prefix))
            .map(|l| l.rsplit_once(' ').unwrap().1.parse::<f64>().unwrap())
            .sum()
    };
    let learned = count(r#"agdrp_decisions_total{policy="sac-agdrp-per-link"}"#);
    assert!(
        learned >= r.next_hop_requests as f64 - 20.0,
        "{learned} of {r:#?}"
    );
    assert_eq!(count("agdrp_policy_fallbacks_total"), 0.0, "{scrape}");
}
