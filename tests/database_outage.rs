//! The database is never on a vehicle's answer path: PostgreSQL stopped for 30 s under the
//! load generator, while a probe vehicle on its own connection times next hops.
//!
//! The server runs on its own throwaway PostgreSQL cluster (scripts/start-postgres on a free
//! port, stopped with scripts/stop-postgres and started again), with a small durable queue
//! (`--store-queue 64`; with the writer's hand-off and the batch in flight about 2,000 records), so that the outage overflows it and the loss accounting is tested
//! too. Checked: the probe's next-hop p99 during the outage against before it (printed; within
//! noise), no probe call past its 1 s deadline or failed, and once the database is back and
//! the queue drained, for each kind, the rows the cell made minus the rows in the database
//! equal `agdrp_store_lost_total{kind}`.

mod common;

use agdrp::api::pb;
use common::serve::{sample, Serve};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const OUTAGE: Duration = Duration::from_secs(30);
const BEFORE: Duration = Duration::from_secs(8);
const AFTER: Duration = Duration::from_secs(8);
const DEADLINE: Duration = Duration::from_secs(1);

fn script(name: &str, port: u16, dir: &Path) -> String {
    let out = Command::new(format!("{}/scripts/{name}", env!("CARGO_MANIFEST_DIR")))
        .env("AGDRP_PG_PORT", port.to_string())
        .env("AGDRP_PG_DIR", dir)
        .stderr(Stdio::inherit())
        .output()
        .unwrap_or_else(|e| panic!("scripts/{name}: {e}"));
    assert!(out.status.success(), "scripts/{name} failed");
    String::from_utf8(out.stdout).unwrap().trim().to_owned()
}

/// The test's own cluster, stopped and removed however the test ends.
struct Cluster {
    port: u16,
    dir: std::path::PathBuf,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(format!(
            "{}/scripts/stop-postgres",
            env!("CARGO_MANIFEST_DIR")
        ))
        .env("AGDRP_PG_PORT", self.port.to_string())
        .env("AGDRP_PG_DIR", &self.dir)
        .status();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The p-quantile of `v` (sorted in place), in ms.
fn quantile(v: &mut [Duration], p: f64) -> f64 {
    v.sort();
    let i = ((v.len() as f64 * p).ceil() as usize).clamp(1, v.len()) - 1;
    v[i].as_secs_f64() * 1e3
}

async fn scrape(http: std::net::SocketAddr) -> String {
    common::http::get(http, "/metrics").await.body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_stopped_for_30_s_under_load_delays_no_answer_and_every_lost_row_is_counted() {
    if common::db::postgres_admin_url().is_none() {
        return; // skipped with a warning (fails under CI=true)
    }
    let port = common::serve::free_port();
    let dir = std::path::PathBuf::from(format!("/tmp/agdrp-pg-outage-{port}"));
    let url = script("start-postgres", port, &dir);
    let _cluster = Cluster {
        port,
        dir: dir.clone(),
    };
    let mut flags = vec![
        "--database",
        &url,
        "--store-queue",
        "64",
        "--time-scale",
        "10",
        "--snapshot-interval-s",
        "1",
    ];
    flags.extend(common::serve::OPEN_LIMITS);
    let serve = Serve::start(None, &flags);
    let mut load = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(["loadgen", "--target", &format!("http://{}", serve.grpc)])
        .args([
            "--scenario",
            "tiny",
            "--vehicles",
            "40",
            "--id-prefix",
            "fleet",
        ])
        .args([
            "--duration",
            &format!("{}s", (BEFORE + OUTAGE + AFTER).as_secs() + 4),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("agdrp loadgen starts");

    // The probe: one vehicle on its own connection, asking its next hop every 10 ms.
    let mut probe = serve.vehicles().await;
    probe
        .attach(pb::AttachRequest {
            vehicle_id: "probe".into(),
            origin: "r0c0".into(),
            destination: "r1c2".into(),
        })
        .await
        .expect("the probe attaches");
    let begun = Instant::now();
    let (mut before, mut during, mut after) = (Vec::new(), Vec::new(), Vec::new());
    let mut failures = Vec::new();
    let mut stopped = false;
    let mut restarted = false;
    let mut full_at_end = 0.0;
    while begun.elapsed() < BEFORE + OUTAGE + AFTER {
        let t = begun.elapsed();
        if !stopped && t >= BEFORE {
            script("stop-postgres", port, &dir);
            stopped = true;
        }
        if !restarted && t >= BEFORE + OUTAGE {
            full_at_end = sample(&scrape(serve.http).await, "agdrp_durable_queue_depth");
            script("start-postgres", port, &dir);
            restarted = true;
        }
        let mut req = common::vehicles::with_token(
            pb::NextHopRequest {
                vehicle_id: "probe".into(),
                at: "r0c0".into(),
            },
            &probe.token("probe"),
        );
        req.set_timeout(DEADLINE);
        let sent = Instant::now();
        let r = tokio::time::timeout(DEADLINE, probe.raw.next_hop(req)).await;
        let took = sent.elapsed();
        match r {
            Ok(Ok(_)) => {}
            Ok(Err(s)) => failures.push(format!("at {t:?}: {:?} {}", s.code(), s.message())),
            Err(_) => failures.push(format!("at {t:?}: no answer within {DEADLINE:?}")),
        }
        let phase = if !stopped {
            &mut before
        } else if !restarted {
            &mut during
        } else {
            &mut after
        };
        phase.push(took);
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let _ = load.wait();
    // Drained: the database's counts stop moving and the writer's queue is empty.
    let store = agdrp::store::Store::open(&url).await.unwrap();
    let mut last = None;
    let drain = Instant::now();
    let (counts, scraped) = loop {
        tokio::time::sleep(Duration::from_secs(1)).await;
        let c = store.counts().await.unwrap();
        let m = scrape(serve.http).await;
        // Snapshots go on (one a second); the cell's records must have stopped moving.
        let now = (c.trips, c.open_trips, c.decisions);
        let queued =
            sample(&m, "agdrp_store_queue_depth") + sample(&m, "agdrp_durable_queue_depth");
        if last == Some(now) && queued == 0.0 {
            break (c, m);
        }
        assert!(
            drain.elapsed() < Duration::from_secs(60),
            "the store never drained"
        );
        last = Some(now);
    };
    let ended = common::db::all_trips(&store)
        .await
        .iter()
        .filter(|t| t.outcome.is_some())
        .count() as u64;
    let made_decisions: f64 = scraped
        .lines()
        .filter(|l| l.starts_with("agdrp_decisions_total{"))
        .filter_map(|l| l.rsplit_once(' ')?.1.parse::<f64>().ok())
        .sum();
    let made_starts = sample(&scraped, "agdrp_trips_started_total");
    let made_ends: f64 = scraped
        .lines()
        .filter(|l| l.starts_with("agdrp_trips_ended_total{"))
        .filter_map(|l| l.rsplit_once(' ')?.1.parse::<f64>().ok())
        .sum();
    let lost = |kind: &str| {
        sample(
            &scraped,
            &format!("agdrp_store_lost_total{{kind=\"{kind}\"}}"),
        )
    };
    let shed = scraped
        .lines()
        .filter(|l| l.starts_with("agdrp_calls_refused_total{") && l.contains("store_behind"))
        .filter_map(|l| l.rsplit_once(' ')?.1.parse::<f64>().ok())
        .sum::<f64>();
    let (b99, d99, a99) = (
        quantile(&mut before, 0.99),
        quantile(&mut during, 0.99),
        quantile(&mut after, 0.99),
    );
    println!(
        "probe next hop p50/p99 ms: before {:.2}/{b99:.2} ({} calls), during the outage {:.2}/{d99:.2} ({}), after {:.2}/{a99:.2} ({}); \
         decisions made {made_decisions}, stored {}, lost {}; trip starts made {made_starts}, stored {}, lost {}; \
         trip ends made {made_ends}, stored {ended}, lost {}; calls shed as store_behind {shed}",
        quantile(&mut before, 0.5),
        before.len(),
        quantile(&mut during, 0.5),
        during.len(),
        quantile(&mut after, 0.5),
        after.len(),
        counts.decisions,
        lost("decision"),
        counts.trips,
        lost("trip_started"),
        lost("trip_ended"),
    );
    serve.stop();

    assert!(
        failures.is_empty(),
        "probe calls failed or ran past their deadline: {failures:#?}"
    );
    assert!(
        during.len() > 100,
        "the probe kept asking during the outage"
    );
    assert!(
        d99 <= (3.0 * b99).max(b99 + 20.0),
        "next-hop p99 during the outage {d99:.2} ms against {b99:.2} ms before"
    );
    assert!(lost("decision") > 0.0, "the outage overflowed the queue");
    assert_eq!(
        full_at_end, 64.0,
        "the durable queue was full at the end of the outage"
    );
    assert_eq!(made_decisions - counts.decisions as f64, lost("decision"));
    assert_eq!(made_starts - counts.trips as f64, lost("trip_started"));
    assert_eq!(made_ends - ended as f64, lost("trip_ended"));
}
