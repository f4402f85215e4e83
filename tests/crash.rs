//! The crash campaign: `agdrp serve` SIGKILLed at a random moment under the load generator,
//! restarted, and the durability rule (docs/PERSISTENCE.md) checked against what the vehicles
//! were told — the load generator's `--journal` of every acknowledged trip start and end.
//!
//! Each kill alternates the mode: `--durability queued` (every acknowledgement older than the
//! bound, [`QUEUED_BOUND_MS`], must be in the database) and `--durability commit` (every
//! acknowledgement must be). After each restart nothing may stay open past the resume window
//! (the restart suspends a crash's trips for their vehicles to resume; unresumed, they end as
//! `interrupted`). `AGDRP_CRASH_KILLS`
//! (default 10) kills per database; `scripts/crash-campaign` runs the long form (200 each).
//! `AGDRP_CRASH_SEED` repeats a campaign's kill moments.

mod common;

use agdrp::loadgen::journal::{self, Acked};
use agdrp::store::{Store, TripOutcome};
use common::db::{on_postgres, on_sqlite};
use common::serve::Serve;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Under `queued`, an acknowledgement at least this old at the kill must have been written:
/// the writer commits every 50 ms, so this is the flush interval and a commit with room to
/// spare on a loaded test machine.
const QUEUED_BOUND_MS: i64 = 1000;

/// What one campaign saw.
#[derive(Debug, Default)]
struct Tally {
    kills: u32,
    /// Acknowledgements the rule covers, checked against the database.
    checked: u64,
    /// Of those, missing or wrong in the database: must stay 0.
    lost: Vec<String>,
    /// Acknowledgements within the queued bound (not covered), and how many were missing.
    within_bound: u64,
    within_bound_missing: u64,
    interrupted: u64,
}

/// A small deterministic generator for the kill moments.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0 % n
    }
}

fn now_ms() -> i64 {
    agdrp::api::now_ms()
}

fn kills() -> u32 {
    std::env::var("AGDRP_CRASH_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10)
}

fn serve_args<'a>(url: &'a str, mode: &'a str) -> Vec<&'a str> {
    vec![
        "--database",
        url,
        "--durability",
        mode,
        "--time-scale",
        "25",
    ]
    .into_iter()
    .chain(common::serve::OPEN_LIMITS)
    .collect()
}

async fn campaign(url: String) {
    let seed = std::env::var("AGDRP_CRASH_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| (now_ms() as u64) | 1);
    let mut rng = Rng(seed);
    let dir = tempfile::tempdir().unwrap();
    let mut t = Tally::default();
    let began = Instant::now();
    for k in 0..kills() {
        let mode = if k % 2 == 0 { "queued" } else { "commit" };
        let serve = Serve::start(None, &serve_args(&url, mode));
        let journal_path = dir.path().join(format!("journal-{k}"));
        let mut load = Command::new(common::serve::agdrp_bin())
            .args(["loadgen", "--target", &format!("http://{}", serve.grpc)])
            .args(["--scenario", "tiny", "--vehicles", "30", "--duration", "3s"])
            .args(["--id-prefix", &format!("c{k}")])
            .arg("--journal")
            .arg(&journal_path)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("agdrp loadgen starts");
        // Anywhere from the attach burst to after the fleet detached.
        std::thread::sleep(Duration::from_millis(200 + rng.below(4_500)));
        let killed_at = now_ms();
        serve.kill();
        t.kills += 1;
        let deadline = Instant::now() + Duration::from_secs(30);
        while load.try_wait().unwrap().is_none() {
            if Instant::now() > deadline {
                let _ = load.kill();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = load.wait();
        // The restart reconciles before it serves and suspends the trips left open for their
        // vehicles to resume; nobody resumes them here, and past the window (1 s) they end as
        // `interrupted`. Stopping it then leaves nothing open.
        let mut again = serve_args(&url, mode);
        again.extend(["--resume-window-s", "1"]);
        let restarted = Serve::start(None, &again);
        std::thread::sleep(Duration::from_millis(2_300));
        let log = restarted.stop();
        assert!(
            log.iter().any(|l| l.contains("database reconciled")),
            "the restart reconciles: {log:?}"
        );
        let store = Store::open(&url).await.unwrap();
        assert_eq!(
            store.counts().await.unwrap().open_trips,
            0,
            "nothing left open after kill {k}"
        );
        // No journal: the load generator was killed before it attached anything.
        let acked = if journal_path.exists() {
            journal::read(&journal_path).unwrap()
        } else {
            Vec::new()
        };
        for e in acked {
            let covered = mode == "commit" || e.at_ms <= killed_at - QUEUED_BOUND_MS;
            let row = store.trip(&e.session).await.unwrap();
            let ok = match (e.what, &row) {
                (_, None) => false,
                (Acked::Attach, Some(r)) => r.vehicle_id == e.vehicle,
                (Acked::Arrived, Some(r)) => r.outcome == Some(TripOutcome::Arrived),
                (Acked::Detached, Some(r)) => r.outcome == Some(TripOutcome::Detached),
            };
            if covered {
                t.checked += 1;
                if !ok {
                    t.lost.push(format!(
                        "kill {k} ({mode}, {} ms before it): {:?} {} {} -> {row:?}",
                        killed_at - e.at_ms,
                        e.what,
                        e.vehicle,
                        e.session
                    ));
                }
            } else {
                t.within_bound += 1;
                t.within_bound_missing += u64::from(!ok);
            }
        }
        store.close().await;
    }
    let store = Store::open(&url).await.unwrap();
    t.interrupted = common::db::all_trips(&store)
        .await
        .iter()
        .filter(|r| r.outcome == Some(TripOutcome::Interrupted))
        .count() as u64;
    println!(
        "crash campaign on {}: seed {seed}, {} kills in {:.0} s, {} acknowledgements checked, {} lost against the rule; {} within the queued bound ({} of them not yet written), {} trips interrupted",
        url.split(':').next().unwrap_or("?"),
        t.kills,
        began.elapsed().as_secs_f64(),
        t.checked,
        t.lost.len(),
        t.within_bound,
        t.within_bound_missing,
        t.interrupted
    );
    assert!(t.checked > 0, "the campaign checked nothing: {t:?}");
    assert!(
        t.lost.is_empty(),
        "rows lost against the rule (seed {seed}): {:#?}",
        t.lost
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_under_load_loses_nothing_the_rule_covers_on_sqlite() {
    on_sqlite(campaign).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_under_load_loses_nothing_the_rule_covers_on_postgres() {
    on_postgres(campaign).await;
}
