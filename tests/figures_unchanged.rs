//! Same seed, same run, bit for bit, across restructurings: `agdrp simulate --json` for every
//! router × scheduler on `tiny` and `paper` (and two on `congested`), and `agdrp evaluate
//! --json` of the shipped `paper` policy, give exactly the figures recorded in
//! `tests/golden/` before the live-cell restructuring (issue #22), wall-clock fields aside.
//! `scripts/check-figures` checks every recorded figure (all of `congested`, and the shipped
//! `congested` policy) with the release binary.

use serde_json::Value;
use std::process::Command;

/// The JSON of `agdrp ARGS`, without what differs between two runs (wall-clock time).
fn run(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(args)
        .output()
        .expect("agdrp runs");
    assert!(
        out.status.success(),
        "agdrp {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    strip(v)
}

/// Keys added after the figures were recorded (new figures, not changed ones).
const ADDED: [&str; 1] = ["max_aoi_slots"];

fn strip(v: Value) -> Value {
    const WALL: [&str; 4] = ["wall_s", "steps_per_s", "wall_s_ci95", "steps_per_s_ci95"];
    match v {
        Value::Object(m) => Value::Object(
            m.into_iter()
                .filter(|(k, _)| !WALL.contains(&k.as_str()) && !ADDED.contains(&k.as_str()))
                .map(|(k, x)| (k, strip(x)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.into_iter().map(strip).collect()),
        x => x,
    }
}

fn golden(name: &str) -> Value {
    let path = format!("{}/tests/golden/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

const ROUTERS: [&str; 4] = ["shortest-free-flow", "travel-time", "aoi-aware", "oracle"];
const SCHEDULERS: [&str; 3] = ["round-robin", "max-age-first", "random"];

fn simulate_matches(scenario: &str, router: &str, scheduler: &str, recorded: &Value) {
    let key = format!("{scenario}-{router}-{scheduler}");
    let got = run(&[
        "simulate",
        "--scenario",
        scenario,
        "--router",
        router,
        "--scheduler",
        scheduler,
        "--json",
    ]);
    assert_eq!(got, recorded[&key], "simulate {key} changed");
}

#[test]
fn every_router_and_scheduler_simulates_tiny_and_paper_exactly_as_recorded() {
    let recorded = golden("simulate.json");
    for scenario in ["tiny", "paper"] {
        for router in ROUTERS {
            for scheduler in SCHEDULERS {
                simulate_matches(scenario, router, scheduler, &recorded);
            }
        }
    }
}

#[test]
fn congested_simulates_exactly_as_recorded() {
    let recorded = golden("simulate.json");
    simulate_matches("congested", "aoi-aware", "round-robin", &recorded);
    simulate_matches("congested", "travel-time", "max-age-first", &recorded);
}

#[test]
fn the_shipped_paper_policy_evaluates_exactly_as_recorded() {
    let recorded = golden("evaluate-paper.json");
    let policy = format!(
        "{}/policies/sac-agdrp-per-vehicle-paper.safetensors",
        env!("CARGO_MANIFEST_DIR")
    );
    let got = run(&[
        "evaluate",
        "--policy",
        &policy,
        "--scenario",
        "paper",
        "--seeds",
        "1001,1002",
        "--json",
    ]);
    let per_seed = |v: &Value| v["per_seed"].as_array().expect("per_seed").clone();
    let want: Vec<Value> = per_seed(&recorded)
        .into_iter()
        .filter(|r| [1001, 1002].contains(&r["seed"].as_u64().unwrap_or(0)))
        .collect();
    assert_eq!(want.len(), 2);
    assert_eq!(
        per_seed(&got),
        want,
        "the shipped paper policy's episodes changed"
    );
}
