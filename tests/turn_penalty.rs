//! A scenario's `policy.turn_penalty_s` reaches the served routers: on a 3×3 grid whose
//! staircase path is a centimetre shorter than the others (as a SUMO grid's lengths differ by
//! junction geometry), the server's free-flow next hops climb the staircase, three turns;
//! with a 2 s turn penalty they cross with one, over a path as many hops long.

mod common;

use agdrp::api::pb;
use agdrp::cli::load_scenario;
use common::server::{within, Server};

/// A 3×3 grid of 200 m blocks (`rRcC` at x = 200·C, y = 200·R) whose staircase
/// r0c0 → r0c1 → r1c1 → r1c2 → r2c2 is 199.99 m a block; the scenario routes by free flow.
fn scenario(dir: &std::path::Path, turn_penalty_s: f64) -> agdrp::sim::Scenario {
    let mut nodes = Vec::new();
    let mut roads = Vec::new();
    let stair = ["r0c0-r0c1", "r0c1-r1c1", "r1c1-r1c2", "r1c2-r2c2"];
    for r in 0..3 {
        for c in 0..3 {
            nodes.push(format!(
                r#"{{"id": "r{r}c{c}", "x_m": {}, "y_m": {}}}"#,
                200 * c,
                200 * r
            ));
            for (r2, c2) in [(r, c + 1), (r + 1, c)] {
                if r2 < 3 && c2 < 3 {
                    let id = format!("r{r}c{c}-r{r2}c{c2}");
                    let len = if stair.contains(&id.as_str()) {
                        199.99
                    } else {
                        200.0
                    };
                    roads.push(format!(
                        r#"{{"id": "{id}", "from": "r{r}c{c}", "to": "r{r2}c{c2}", "length_m": {len}}}"#
                    ));
                }
            }
        }
    }
    let net = dir.join("grid.json");
    std::fs::write(
        &net,
        format!(
            r#"{{"intersections": [{}], "roads": [{}]}}"#,
            nodes.join(", "),
            roads.join(", ")
        ),
    )
    .unwrap();
    let path = dir.join("grid.toml");
    std::fs::write(
        &path,
        format!(
            "name = \"stairs\"\n[network]\nfile = \"grid.json\"\n[fleet]\nvehicles = 4\n[radio]\nrbs = 2\n[policy]\nturn_penalty_s = {turn_penalty_s:?}\n"
        ),
    )
    .unwrap();
    load_scenario(path.to_str().unwrap()).unwrap()
}

/// The intersections a vehicle attached at r0c0 for r2c2 is sent through, following its hops.
async fn route(turn_penalty_s: f64) -> Vec<String> {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common::server::tiny();
    cfg.scenario = scenario(dir.path(), turn_penalty_s);
    cfg.policy = None;
    cfg.router = "shortest-free-flow".into();
    let server = Server::start_with(cfg).await;
    let mut c = server.client().await;
    within(c.attach(pb::AttachRequest {
        vehicle_id: "car-1".into(),
        origin: "r0c0".into(),
        destination: "r2c2".into(),
    }))
    .await
    .unwrap();
    let mut at = "r0c0".to_string();
    let mut path = vec![at.clone()];
    loop {
        let h = within(c.next_hop(pb::NextHopRequest {
            vehicle_id: "car-1".into(),
            at: at.clone(),
        }))
        .await
        .unwrap()
        .into_inner();
        if h.arrived {
            break;
        }
        at = h.next_intersection;
        path.push(at.clone());
        assert!(path.len() <= 10, "no arrival: {path:?}");
    }
    server.shutdown().await;
    path
}

/// Changes of direction along a path of `rRcC` names.
fn turns(path: &[String]) -> usize {
    let rc = |s: &str| -> (i32, i32) {
        let (r, c) = s[1..].split_once('c').unwrap();
        (r.parse().unwrap(), c.parse().unwrap())
    };
    let steps: Vec<(i32, i32)> = path
        .windows(2)
        .map(|w| {
            let (a, b) = (rc(&w[0]), rc(&w[1]));
            (b.0 - a.0, b.1 - a.1)
        })
        .collect();
    steps.windows(2).filter(|s| s[0] != s[1]).count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_turn_penalty_in_the_scenario_straightens_the_served_route() {
    let plain = route(0.0).await;
    assert_eq!(
        plain,
        ["r0c0", "r0c1", "r1c1", "r1c2", "r2c2"],
        "free flow alone follows the centimetres"
    );
    assert_eq!(turns(&plain), 3);
    let straight = route(2.0).await;
    assert_eq!(straight.len(), plain.len(), "{straight:?}");
    assert_eq!(turns(&straight), 1, "{straight:?}");
}
