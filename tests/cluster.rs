//! Cells of one city on a real `nats-server` (JetStream), each a real `agdrp serve --cell`:
//! the estimates of one cell's roads reach the other, liveness follows a SIGKILL, and a NATS
//! restart is ridden out (docs/CLUSTER.md).
//!
//! The fleet is driven against cell 0 only: cell 1 has no vehicles of its own, so any flow it
//! sees on a road came from cell 0's published batches.

mod common;

use agdrp::cli::load_scenario;
use agdrp::loadgen::LoadgenConfig;
use common::http::{get, get_json};
use common::nats::Nats;
use common::serve::{sample, Serve, OPEN_LIMITS};
use std::time::{Duration, Instant};

/// `agdrp serve --scenario paper` as cell `id` of a 1x2 city on `nats`, handovers off (these
/// tests watch what crosses between cells without vehicles crossing; `handover.rs` has them on).
fn cell(nats: &Nats, id: u32) -> Serve {
    let (id, url) = (id.to_string(), nats.url());
    let mut args = vec![
        "--handover-timeout-ms",
        "0",
        "--scenario",
        "paper",
        "--cell",
        &id,
        "--nats",
        &url,
        "--cells",
        "1x2",
        "--cell-ttl-s",
        "2",
        "--cell-heartbeat-ms",
        "250",
    ];
    args.extend(OPEN_LIMITS);
    Serve::start(None, &args)
}

/// Drives the `paper` fleet against `s` for `secs` seconds in the background.
fn drive(s: &Serve, secs: u64) -> tokio::task::JoinHandle<()> {
    let mut lg = LoadgenConfig::new(
        format!("http://{}", s.grpc),
        load_scenario("paper").unwrap(),
    );
    lg.duration = Some(Duration::from_secs(secs));
    tokio::spawn(async move {
        agdrp::loadgen::run(lg).await.expect("the fleet ran");
    })
}

/// Σ F̂ over every link as `s` sees it.
async fn flow_seen(s: &Serve) -> f64 {
    let roads = get_json(s.http, "/api/v1/roads").await;
    roads["roads"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["estimated_flow"].as_f64().unwrap())
        .sum()
}

/// Polls `check` every 100 ms until it holds or `limit` passes.
async fn eventually<F: std::future::Future<Output = bool>>(
    limit: Duration,
    mut check: impl FnMut() -> F,
) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if check().await {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

async fn metrics(s: &Serve) -> String {
    get(s.http, "/metrics").await.body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cell_plans_with_the_roads_another_cell_published_and_sees_it_alive() {
    let nats = Nats::start();
    let (c0, c1) = (cell(&nats, 0), cell(&nats, 1));
    assert_eq!(
        flow_seen(&c1).await,
        0.0,
        "cell 1 has no vehicles of its own"
    );
    let fleet = drive(&c0, 20);
    assert!(
        eventually(Duration::from_secs(20), || async {
            flow_seen(&c1).await > 0.0
        })
        .await,
        "cell 1 never saw cell 0's vehicles on cell 0's roads"
    );
    // Heartbeats and estimates are two buckets: the heartbeat may come a beat later.
    let alive = || async { get_json(c1.http, "/api/v1/cells").await["cells"][0]["alive"] == true };
    assert!(
        eventually(Duration::from_secs(10), alive).await,
        "cell 0 never alive to cell 1: {}\ncell 0's log:\n{}\ncell 1's log:\n{}",
        get_json(c1.http, "/api/v1/cells").await,
        c0.log().join("\n"),
        c1.log().join("\n")
    );
    let cells = get_json(c1.http, "/api/v1/cells").await;
    assert_eq!(cells["this"], 1);
    let zero = &cells["cells"][0];
    assert_eq!(zero["alive"], true, "{cells}");
    assert_eq!(zero["grpc"], c0.grpc.to_string(), "{cells}");
    let owners: Vec<u64> = cells["link_cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .collect();
    assert_eq!(owners.len(), 48, "one owner per link of the paper grid");
    assert!(owners.contains(&0) && owners.contains(&1) && owners.iter().all(|&c| c < 2));
    let net = get_json(c1.http, "/api/v1/network").await;
    assert_eq!(
        net["base_station"]["x_m"], cells["cells"][1]["x_m"],
        "the BS drawn at its site"
    );
    let lag = zero["estimate_lag_s"].as_f64().expect("a lag");
    assert!(lag < 1.0, "estimates took {lag} s on loopback");
    let m0 = metrics(&c0).await;
    assert_eq!(sample(&m0, "agdrp_cluster_nats_connected"), 1.0);
    assert!(sample(&m0, "agdrp_cluster_published_total{kind=\"estimates\"}") > 10.0);
    assert!(sample(&m0, "agdrp_cluster_received_total{cell=\"1\"}") > 10.0);
    let one_alive =
        || async { sample(&metrics(&c0).await, "agdrp_cluster_peer_alive{cell=\"1\"}") == 1.0 };
    assert!(
        eventually(Duration::from_secs(10), one_alive).await,
        "cell 1 never alive to cell 0: {}\ncell 0's log:\n{}\ncell 1's log:\n{}",
        get_json(c0.http, "/api/v1/cells").await,
        c0.log().join("\n"),
        c1.log().join("\n")
    );
    fleet.abort();
    c1.stop();
    c0.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_cell_is_dead_to_the_others_within_its_ttl_and_its_roads_age() {
    let nats = Nats::start();
    let (c0, c1) = (cell(&nats, 0), cell(&nats, 1));
    let alive = |s: &Serve| {
        let http = s.http;
        async move { get_json(http, "/api/v1/cells").await["cells"][1]["alive"] == true }
    };
    assert!(
        eventually(Duration::from_secs(10), || alive(&c0)).await,
        "cell 1 seen alive"
    );
    let aoi_of_cell1 = |s: &Serve| {
        let http = s.http;
        async move {
            let roads = get_json(http, "/api/v1/roads").await;
            let r = roads["roads"].as_array().unwrap().clone();
            r.iter()
                .map(|r| r["mean_aoi_s"].as_f64().unwrap())
                .fold(0.0, f64::max)
        }
    };
    let before = aoi_of_cell1(&c0).await;
    let killed = Instant::now();
    c1.kill();
    assert!(
        eventually(Duration::from_secs(5), || async { !alive(&c0).await }).await,
        "cell 1 still alive to cell 0 5 s after its SIGKILL"
    );
    let dead_after = killed.elapsed();
    assert!(
        dead_after <= Duration::from_secs(4),
        "dead after {dead_after:?}: TTL 2 s + heartbeat"
    );
    let gauge =
        || async { sample(&metrics(&c0).await, "agdrp_cluster_peer_alive{cell=\"1\"}") == 0.0 };
    assert!(
        eventually(Duration::from_secs(1), gauge).await,
        "the gauge follows within 250 ms"
    );
    // Its last estimates stay, ageing: the oldest road is older than the time since the kill.
    let after = aoi_of_cell1(&c0).await;
    assert!(
        after >= before + dead_after.as_secs_f64() - 0.5,
        "ages {before} → {after}"
    );
    // Cell 0 still serves.
    let fleet = drive(&c0, 3);
    fleet.await.unwrap();
    c0.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cells_keep_routing_through_a_nats_restart_and_catch_up_after_it() {
    let mut nats = Nats::start();
    let (c0, c1) = (cell(&nats, 0), cell(&nats, 1));
    let received = |s: &Serve| {
        let http = s.http;
        async move {
            let m = get(http, "/metrics").await.body;
            let series = "agdrp_cluster_received_total{cell=\"0\"} ";
            m.lines()
                .find_map(|l| l.strip_prefix(series))
                .map_or(0.0, |v| v.parse().unwrap())
        }
    };
    assert!(
        eventually(Duration::from_secs(10), || async {
            received(&c1).await > 5.0
        })
        .await
    );
    let fleet = drive(&c0, 12);
    nats.kill();
    let down = received(&c1).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(
        sample(&metrics(&c0).await, "agdrp_cluster_nats_connected"),
        0.0
    );
    // Routing goes on without NATS: the summary still advances and the fleet still runs.
    let slot = get_json(c0.http, "/api/v1/summary").await["slot"]
        .as_u64()
        .unwrap();
    assert!(slot > 0);
    nats.restart();
    assert!(
        eventually(Duration::from_secs(20), || async {
            received(&c1).await > down + 5.0
        })
        .await,
        "cell 1 did not hear cell 0 again within 20 s of the NATS restart"
    );
    assert_eq!(
        sample(&metrics(&c1).await, "agdrp_cluster_nats_connected"),
        1.0
    );
    fleet.await.unwrap();
    c1.stop();
    c0.stop();
}
