//! The `agdrp` binary as a user meets it: the JSON contract, the comparison table, and clear
//! errors for bad input.

mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

fn agdrp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(args)
        .output()
        .expect("run agdrp")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn simulate_json_prints_exactly_one_object_with_the_contract_keys() {
    let o = agdrp(&[
        "simulate",
        "--scenario",
        "scenarios/tiny.toml",
        "--router",
        "travel-time",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.trim().lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for key in common::JSON_CONTRACT_KEYS {
        assert!(
            v.get(key).is_some_and(|x| x.is_number()),
            "missing or non-numeric {key}: {v}"
        );
    }
    assert_eq!(v["vehicles"], 6);
    assert_eq!(v["aoi_bound_slots"], 1.0);
    let aoi = v["mean_aoi_slots"].as_f64().unwrap();
    assert!((v["mean_aoi_ms"].as_f64().unwrap() - aoi * 100.0).abs() < 1e-9);
}

#[test]
fn simulate_writes_a_per_slot_trace() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let o = agdrp(&[
        "simulate",
        "--scenario",
        "tiny",
        "--json",
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let csv = std::fs::read_to_string(trace).unwrap();
    assert_eq!(csv.lines().count() as u64, 1 + v["steps"].as_u64().unwrap());
}

#[test]
fn compare_prints_every_router_and_scheduler() {
    let o = agdrp(&[
        "simulate",
        "--scenario",
        "tiny",
        "--compare",
        "--seeds",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    for name in agdrp::policy::ROUTERS
        .iter()
        .chain(&agdrp::policy::SCHEDULERS)
    {
        assert!(text.contains(name), "{name} missing from\n{text}");
    }
    let o = agdrp(&[
        "simulate",
        "--scenario",
        "tiny",
        "--compare",
        "--seeds",
        "2",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["rows"].as_array().unwrap().len(), 16);
}

#[test]
fn bad_scenarios_fail_with_an_error_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "typo.toml",
            "name = \"x\"\n[fleet]\nvehicels = 4\n",
            "vehicels",
        ),
        (
            "range.toml",
            "name = \"x\"\n[radio]\nrbs = 0\n",
            "radio.rbs",
        ),
        ("syntax.toml", "name = \"x\"\n[fleet\n", "malformed"),
        (
            "net.toml",
            "name = \"x\"\n[network]\nfile = \"missing.json\"\n",
            "missing.json",
        ),
    ];
    for (file, text, needle) in cases {
        let p = write(&dir, file, text);
        let o = agdrp(&["simulate", "--scenario", p.to_str().unwrap(), "--json"]);
        assert!(!o.status.success(), "{file} should fail");
        assert!(o.stdout.is_empty(), "{file}: nothing on stdout");
        assert!(stderr(&o).contains(needle), "{file}: {}", stderr(&o));
    }
    let o = agdrp(&["simulate", "--scenario", "tiny", "--router", "teleport"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("teleport") && stderr(&o).contains("aoi-aware"),
        "{}",
        stderr(&o)
    );
    let o = agdrp(&["simulate", "--scenario", "tiny", "--seed", "minus-one"]);
    assert!(
        !o.status.success() && stderr(&o).contains("--seed"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_scenario_can_bring_its_own_json_network() {
    let dir = tempfile::tempdir().unwrap();
    write(
        &dir,
        "tri.json",
        r#"{"intersections":[{"id":"A","x_m":0,"y_m":0},{"id":"B","x_m":300,"y_m":0},{"id":"C","x_m":300,"y_m":300},
                             {"id":"D","x_m":0,"y_m":300}],
            "roads":[{"id":"AB","from":"A","to":"B","length_m":300},{"id":"BC","from":"B","to":"C","length_m":300},
                     {"id":"CD","from":"C","to":"D","length_m":300,"capacity":2},{"id":"DA","from":"D","to":"A","length_m":300}]}"#,
    );
    let p = write(
        &dir,
        "s.toml",
        "name = \"tri\"\n[network]\nfile = \"tri.json\"\n[fleet]\nvehicles = 5\n",
    );
    let o = agdrp(&["simulate", "--scenario", p.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["arrived"], 5);
    write(
        &dir,
        "bad.json",
        r#"{"intersections":[{"id":"A","x_m":0,"y_m":0}],"roads":[{"id":"r","from":"A","to":"Q","length_m":1}]}"#,
    );
    let p = write(
        &dir,
        "b.toml",
        "name = \"b\"\n[network]\nfile = \"bad.json\"\n",
    );
    let o = agdrp(&["simulate", "--scenario", p.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("\"Q\"") && stderr(&o).contains("bad.json"),
        "{}",
        stderr(&o)
    );
}
