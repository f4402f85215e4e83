//! `agdrp loadgen --probe`, `--rate` and `--churn` against the real server binary on port 0,
//! each for about two seconds: their JSON reports must add up.

mod common;

use common::serve::Serve;
use serde_json::Value;
use std::process::Command;

/// `agdrp loadgen --target <server> --scenario tiny --json <args>`: its report.
fn loadgen(server: &Serve, args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(["loadgen", "--target", &format!("http://{}", server.grpc)])
        .args(["--scenario", "tiny", "--json"])
        .args(args)
        .output()
        .expect("agdrp loadgen runs");
    assert!(
        out.status.success(),
        "loadgen {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("a JSON report")
}

/// The server's `/metrics` (HTTP/1.0: the server closes when done).
fn scrape(http: std::net::SocketAddr) -> String {
    use std::io::{Read as _, Write as _};
    let mut c = std::net::TcpStream::connect(http).unwrap();
    c.write_all(b"GET /metrics HTTP/1.0\r\n\r\n").unwrap();
    let mut s = String::new();
    c.read_to_string(&mut s).unwrap();
    s
}

fn u(v: &Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v:#}"))
}

/// p50 ≤ p99 ≤ p99.9 ≤ max, and `count` latencies.
fn sane(l: &Value, count: u64) {
    assert_eq!(l["count"].as_u64(), Some(count), "{l}");
    let q = |k: &str| l[k].as_f64().unwrap();
    assert!(q("p50_ms") > 0.0, "{l}");
    assert!(
        q("p50_ms") <= q("p99_ms") && q("p99_ms") <= q("p999_ms") && q("p999_ms") <= q("max_ms"),
        "{l}"
    );
}

#[test]
fn the_probe_times_next_hops_and_reports_on_its_grants() {
    let server = Serve::start(None, &["--policy", "aoi-aware"]);
    let r = loadgen(
        &server,
        &[
            "--probe",
            "--probe-interval",
            "20ms",
            "--duration",
            "2s",
            "--id-prefix",
            "probe-t",
        ],
    );
    assert_eq!(r["vehicle_id"], "probe-t");
    assert_eq!(u(&r, "errors"), 0, "{r:#}");
    let hops = u(&r, "next_hops");
    assert!(
        (50..=110).contains(&hops),
        "{hops} next hops in 2 s at 20 ms: {r:#}"
    );
    sane(&r["latency"]["next_hop"], hops);
    // tiny's 2 RBs and one vehicle: granted every 10 ms slot (time scale 10), reported on each.
    assert!(u(&r, "grants") >= 20, "{r:#}");
    assert_eq!(u(&r, "reports_sent"), u(&r, "grants"));
    assert_eq!(
        u(&r, "reports_accepted") + u(&r, "reports_refused"),
        u(&r, "reports_sent")
    );
    assert!(u(&r, "reports_accepted") > 0, "{r:#}");
    sane(&r["latency"]["attach"], 1);
    sane(&r["latency"]["detach"], 1);
    server.stop();
}

#[test]
fn the_rate_mode_fires_on_schedule_and_counts_what_the_server_sheds() {
    let server = Serve::start(
        None,
        &[
            "--policy",
            "aoi-aware",
            "--max-vehicles",
            "50",
            "--max-vehicles-per-peer",
            "50",
            "--grpc-max-in-flight",
            "1",
        ],
    );
    let args = |rate: &'static str| {
        [
            "--rate",
            rate,
            "--pool",
            "12",
            "--connections",
            "2",
            "--duration",
            "2s",
            "--deadline",
            "500ms",
        ]
    };
    // Well under what it serves: everything answered, on schedule.
    let r = loadgen(&server, &args("100"));
    let sent = u(&r, "sent");
    assert!(
        (180..=210).contains(&sent),
        "{sent} sent at 100/s for 2 s: {r:#}"
    );
    assert_eq!(u(&r, "accepted"), sent, "{r:#}");
    sane(&r["latency"]["accepted"], sent);
    // One call at a time on the server and bursts of several per ms: some are shed at once.
    let r = loadgen(&server, &args("4000"));
    let sent = u(&r, "sent");
    let shed = u(&r, "shed_unavailable") + u(&r, "shed_resource_exhausted");
    assert!(shed > 0, "{r:#}");
    assert!(u(&r, "accepted") > 0, "{r:#}");
    let failed: u64 = r["errors_by_status"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(u(&r, "accepted") + failed, sent, "{r:#}");
    assert_eq!(
        r["errors_by_status"]["NextHop:Unavailable"].as_u64(),
        Some(u(&r, "shed_unavailable"))
    );
    let scrape = scrape(server.http);
    assert!(
        common::serve::sample(
            &scrape,
            "agdrp_grpc_shed_total{reason=\"server_in_flight\"}"
        ) >= u(&r, "shed_unavailable") as f64
    );
    server.stop();
}

#[test]
fn churn_attaches_then_detaches_under_both_durabilities() {
    let dir = tempfile::tempdir().unwrap();
    for mode in ["queued", "commit"] {
        let db = format!("sqlite://{}/{mode}.db", dir.path().display());
        let server = Serve::start(
            None,
            &[
                "--policy",
                "aoi-aware",
                "--max-vehicles",
                "100",
                "--max-vehicles-per-peer",
                "100",
                "--database",
                &db,
                "--durability",
                mode,
            ],
        );
        let r = loadgen(&server, &["--churn", "--vehicles", "40", "--window", "8"]);
        for phase in ["attach", "detach"] {
            assert_eq!(u(&r[phase], "ok"), 40, "{mode} {phase}: {r:#}");
            assert_eq!(u(&r[phase], "failed"), 0, "{mode} {phase}: {r:#}");
            assert!(r[phase]["per_s"].as_f64().unwrap() > 0.0);
            sane(&r[phase]["latency"], 40);
        }
        server.stop();
    }
}
