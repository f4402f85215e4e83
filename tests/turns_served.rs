//! Banned turns served (issue #26 §2: "a next hop is only ever a real connection"): the server
//! on a network whose shortest way through an intersection is a banned turn never answers it,
//! however the vehicle asks.

mod common;

use agdrp::api::pb;
use agdrp::cli::load_scenario;
use common::server::{within, Server};
use common::vehicles::Vehicles;

/// A — B — C along a street, and a detour B — D — C; arriving from A at B, a vehicle may not
/// go straight on to C (`banned_turns`), so its way to C is through D.
const NETWORK: &str = r#"{
  "intersections": [
    {"id": "A", "x_m": 0, "y_m": 0}, {"id": "B", "x_m": 200, "y_m": 0},
    {"id": "C", "x_m": 400, "y_m": 0}, {"id": "D", "x_m": 300, "y_m": 150}
  ],
  "roads": [
    {"id": "AB", "from": "A", "to": "B", "length_m": 200},
    {"id": "BC", "from": "B", "to": "C", "length_m": 200},
    {"id": "BD", "from": "B", "to": "D", "length_m": 180},
    {"id": "DC", "from": "D", "to": "C", "length_m": 180}
  ],
  "banned_turns": [{"from": "A", "via": "B", "to": "C"}]
}"#;

async fn hop(c: &mut Vehicles, id: &str, at: &str) -> pb::NextHopResponse {
    within(c.next_hop(pb::NextHopRequest {
        vehicle_id: id.into(),
        at: at.into(),
    }))
    .await
    .unwrap()
    .into_inner()
}

async fn attach(c: &mut Vehicles, id: &str, origin: &str) {
    within(c.attach(pb::AttachRequest {
        vehicle_id: id.into(),
        origin: origin.into(),
        destination: "C".into(),
    }))
    .await
    .unwrap();
}

async fn server_on(net: &str, dir: &std::path::Path) -> Server {
    let file = dir.join("net.json");
    std::fs::write(&file, net).unwrap();
    let scenario = dir.join("turns.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"turns\"\nseed = 1\n[network]\nfile = \"{}\"\n[fleet]\nvehicles = 2\n[radio]\nrbs = 2\n",
            file.display()
        ),
    )
    .unwrap();
    let mut cfg = common::server::tiny();
    cfg.scenario = load_scenario(scenario.to_str().unwrap()).unwrap();
    Server::start_with(cfg).await
}

#[tokio::test]
async fn a_vehicle_that_came_from_a_is_never_sent_on_the_banned_turn_and_one_standing_there_is() {
    let dir = tempfile::tempdir().unwrap();
    let server = server_on(NETWORK, dir.path()).await;
    let mut c = server.client().await;
    attach(&mut c, "car-a", "A").await;
    attach(&mut c, "car-b", "B").await;
    let first = hop(&mut c, "car-a", "A").await;
    assert_eq!(first.next_intersection, "B");
    // At B, having come from A: straight on is banned, the detour through D is the way.
    let h = hop(&mut c, "car-a", "B").await;
    assert_eq!(
        (h.next_intersection.as_str(), h.link.as_str()),
        ("D", "B->D"),
        "{h:?}"
    );
    // A vehicle that starts at B came by no link: straight on to C is its shortest way.
    assert_eq!(hop(&mut c, "car-b", "B").await.next_intersection, "C");
    server.shutdown().await;
    // Without the ban the same network sends the first vehicle straight on.
    let open = NETWORK.replace(r#"{"from": "A", "via": "B", "to": "C"}"#, "");
    let dir = tempfile::tempdir().unwrap();
    let server = server_on(&open, dir.path()).await;
    let mut c = server.client().await;
    attach(&mut c, "car-a", "A").await;
    let open_first = hop(&mut c, "car-a", "A").await;
    assert_eq!(open_first.next_intersection, "B");
    assert_eq!(hop(&mut c, "car-a", "B").await.next_intersection, "C");
    server.shutdown().await;
    // The rest-of-route estimate after A → B counts the detour the ban forces (360 m on from B
    // against 200 m straight on).
    let (banned, open) = (
        first.estimated_remaining_travel_time_s,
        open_first.estimated_remaining_travel_time_s,
    );
    assert!(banned > 1.5 * open, "{banned} vs {open}");
}
