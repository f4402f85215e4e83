//! docs/RESULTS.md's `congested` tables are `scripts/paired.py` over the evaluation outputs
//! committed under docs/results/: these tests re-derive the shipped policy's row, the gap
//! decomposition, the SAC agents' heads, the oracle's route audit, the route prior, the
//! residual on the `aoi-aware` router and the fresh-seed figures from those files (and, where
//! said, from the simulator today), so a changed file, script or number cannot go unnoticed;
//! and `scripts/paired.py` refuses files that disagree on a seed.

mod common;

use common::results::{paired, results_md, G};
use std::path::Path;
use std::process::Command;

const M: &str = "docs/results/congested-more-seeds";
const S: &str = "docs/results/congested/summary.json";

fn shipped_and_oracle() -> Vec<String> {
    vec![
        format!("shipped={M}/shipped-1001-1003.json"),
        format!("shipped={M}/shipped-1004-1005.json"),
        format!("shipped={M}/shipped-1006-1015.json"),
        format!("oracle={S}:oracle+round-robin"),
        format!("oracle={M}/oracle+round-robin-1006-1015.json"),
        "--".into(),
        "shipped,oracle".into(),
    ]
}

#[test]
fn the_shipped_policys_congested_figures_in_results_are_reproduced_from_the_committed_files() {
    let o = paired(&shipped_and_oracle());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let row = "12.79 ± 1.40 | 378.31 ± 45.87 | 100.0 | 15 of 15 | -2.5840 ± 0.1615 |";
    assert!(out.contains(&format!("| `shipped` | {row}")), "{out}");
    assert!(
        out.contains("shipped − oracle: +33.83 ± 52.06 s (+9.8%), lower on 3 of 15"),
        "{out}"
    );
    let results = results_md();
    assert!(results.contains(row), "RESULTS.md no longer shows the row");
    assert!(
        results.contains("+33.8 ± 52.1 s"),
        "nor the paired difference"
    );
}

#[test]
fn two_files_that_disagree_on_a_seed_are_refused_by_name() {
    let o = paired(&[
        format!("x={M}/shipped-1006-1015.json"),
        format!("x={M}/sac-agdrp-1006-1015.json"),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("x: seed 1006 differs between files"), "{err}");
}

/// `agdrp evaluate --json` of `policy` on `scenario` for one seed, as a JSON value.
fn evaluate(policy: &str, scenario: &str, seed: &str) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(["evaluate", "--policy", policy, "--scenario", scenario])
        .args(["--seeds", seed, "--json"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("agdrp runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

#[test]
fn the_gap_decomposition_is_what_the_simulator_gives_today_and_what_results_shows() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (variant, policy) in [
        ("congested-kappa0", "travel-time"),
        ("congested-kappa0", "oracle"),
        ("congested", "travel-time"),
        ("congested-rbs4", "aoi-aware"),
    ] {
        let scenario = if variant == "congested" {
            "scenarios/congested.toml".to_string()
        } else {
            format!("{G}/{variant}.toml")
        };
        let now = evaluate(&format!("{policy}+round-robin"), &scenario, "1003");
        let file = root.join(format!("{G}/{variant}-{policy}.json"));
        let text = std::fs::read_to_string(&file).expect("committed evaluation");
        let committed: serde_json::Value = serde_json::from_str(&text).unwrap();
        let seed = committed["per_seed"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["seed"] == 1003)
            .expect("seed 1003 in the committed file");
        assert_eq!(
            common::episode_record(&now["per_seed"][0]),
            common::episode_record(seed),
            "{variant} {policy}: seed 1003 no longer gives the committed run"
        );
    }
    let results = results_md();
    for (variant, printed, shown) in [
        (
            "congested-kappa0",
            "+5.01 ± 2.93 s (+1.5%)",
            "+5.0 ± 2.9 s (+1.5%)",
        ),
        (
            "congested",
            "+46.83 ± 22.07 s (+13.6%)",
            "+46.8 ± 22.1 s (+13.6%)",
        ),
    ] {
        let o = paired(&[
            format!("tt={G}/{variant}-travel-time.json"),
            format!("oracle={G}/{variant}-oracle.json"),
            "--".into(),
            "tt,oracle".into(),
        ]);
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            out.contains(&format!("tt − oracle: {printed}")),
            "{variant}: {out}"
        );
        assert!(
            results.contains(shown),
            "RESULTS.md no longer shows {shown}"
        );
    }
}

#[test]
fn the_sac_agents_heads_table_is_reproduced_from_the_committed_files() {
    let h = "docs/results/congested-heads";
    let o = paired(&[
        format!("routes={h}/sac-agdrp-s1-rbs-rr.json"),
        format!("own={S}:sac-agdrp"),
        format!("own={M}/sac-agdrp-1006-1015.json"),
        "--".into(),
        "routes,own".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("498.82 ± 52.46"), "{out}");
    assert!(out.contains("routes − own: -10.70 ± 33.45 s"), "{out}");
    let results = results_md();
    assert!(results.contains("| 498.82 ± 52.46 |"), "the table row");
    assert!(results.contains("−10.7 ± 33.5"), "the paired difference");
}

#[test]
fn the_route_audit_of_the_oracle_is_what_the_simulator_gives_today() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(["evaluate", "--policy", "oracle+round-robin"])
        .args(["--scenario", "scenarios/congested.toml", "--seeds", "1003"])
        .args(["--json", "--route-audit"])
        .current_dir(root)
        .output()
        .expect("agdrp runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let now: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let file = root.join("docs/results/route-audit/oracle.json");
    let committed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    let seed = committed["route_audit"]["per_seed"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["seed"] == 1003)
        .expect("seed 1003 in the committed audit");
    assert_eq!(
        &now["route_audit"]["per_seed"][0], seed,
        "seed 1003's oracle audit changed"
    );
    assert_eq!(
        seed["truly_dearer"], 0,
        "the oracle never departs to a dearer hop"
    );
    assert_eq!(
        common::episode_record(&now["per_seed"][0]),
        common::episode_record(&committed["per_seed"][2]),
        "seed 1003's oracle run changed"
    );
}

#[test]
fn the_route_prior_table_is_reproduced_from_the_committed_files() {
    let p = "docs/results/congested-prior";
    let o = paired(&[
        format!("agdrp={p}/sac-agdrp-w0.3-s1-eval-1001-1015.json"),
        format!("tt={p}/sac-travel-time-w0.3-s1-eval-1001-1015.json"),
        "--".into(),
        "agdrp,tt".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("474.37 ± 47.71"), "{out}");
    assert!(out.contains("agdrp − tt: +76.63 ± 67.00 s"), "{out}");
    let results = results_md();
    assert!(results.contains("| 474.37 ± 47.71 "), "the table row");
    assert!(results.contains("+76.6 ± 67.0 s"), "the paired difference");
    // W = 3: the seed-1 AGDRP run (evaluated in two halves) against its travel-time twin.
    let o = paired(&[
        format!("agdrp={p}/sac-agdrp-w3-s1-eval-1001-1008.json"),
        format!("agdrp={p}/sac-agdrp-w3-s1-eval-1009-1015.json"),
        format!("tt={p}/sac-travel-time-w3-s1-eval-1001-1015.json"),
        "--".into(),
        "agdrp,tt".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("390.32 ± 67.40"), "{out}");
    assert!(out.contains("agdrp − tt: -26.62 ± 62.06 s"), "{out}");
    assert!(results.contains("| 390.32 ± 67.40 "), "the W = 3 row");
    assert!(results.contains("−26.6 ± 62.1 s"), "the W = 3 difference");
    let o = paired(&[
        format!("agdrp={p}/sac-agdrp-w3-s201-eval-1001-1015.json"),
        format!("tt={p}/sac-travel-time-w3-s201-eval-1001-1008.json"),
        format!("tt={p}/sac-travel-time-w3-s201-eval-1009-1015.json"),
        "--".into(),
        "agdrp,tt".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("agdrp − tt: +3.87 ± 48.72 s"), "{out}");
    assert!(results.contains("+3.9 ± 48.7 s"), "the seed-201 difference");
}

#[test]
fn the_aoi_aware_residual_table_is_reproduced_from_the_committed_files() {
    let p = "docs/results/congested-aoi-base";
    let g = "docs/results/gap-decomposition";
    let o = paired(&[
        format!("a1={p}/sac-agdrp-w3-s1-eval-1001-1015.json"),
        format!("t1={p}/sac-travel-time-w3-s1-eval-1001-1015.json"),
        format!("a201={p}/sac-agdrp-w3-s201-eval-1001-1015.json"),
        format!("t201={p}/sac-travel-time-w3-s201-eval-1001-1015.json"),
        format!("a101={p}/sac-agdrp-w3-s101-eval-1001-1015.json"),
        format!("t101={p}/sac-travel-time-w3-s101-eval-1001-1015.json"),
        format!("base={p}/aoi-aware8+max-age-first-eval-1001-1015.json"),
        format!("oracle={g}/congested-oracle.json"),
        "--".into(),
        "a1,t1".into(),
        "a201,t201".into(),
        "a101,t101".into(),
        "t1,oracle".into(),
        "a201,base".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = results_md();
    for (row, text) in [
        ("369.69 ± 58.86", "| 369.69 ± 58.86 / 100% "),
        ("395.85 ± 41.54", "| 395.85 ± 41.54 / 100% "),
        ("335.56 ± 43.31", "| 335.56 ± 43.31 / 100% "),
        ("324.82 ± 41.08", "| 324.82 ± 41.08 / 100% "),
        ("357.18 ± 36.04", "| 357.18 ± 36.04 / 100% "),
        ("394.31 ± 55.66", "| 394.31 ± 55.66 / 100% "),
        ("365.78 ± 44.66", "| 365.78 ± 44.66 / 100% "),
    ] {
        assert!(out.contains(row), "{row} in {out}");
        assert!(results.contains(text), "the row {text:?}");
    }
    for (pair, text) in [
        ("a1 − t1: +60.29 ± 33.82 s", "+60.3 ± 33.8 s"),
        ("a201 − t201: -32.35 ± 29.01 s", "−32.4 ± 29.0 s"),
        ("a101 − t101: +28.52 ± 40.05 s", "+28.5 ± 40.1"),
        ("t1 − oracle: -8.92 ± 35.44 s", "−8.9 ± 35.4 s"),
        ("a201 − base: -44.87 ± 35.18 s", "−44.9 ± 35.2 s"),
    ] {
        assert!(out.contains(pair), "{pair} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
}

/// Per-seed vehicle travel time of an evaluation file, by seed.
fn per_seed_tt(path: &str) -> std::collections::BTreeMap<u64, f64> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(file).expect("committed file")).unwrap();
    v["per_seed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["seed"].as_u64().unwrap(),
                r["mean_vehicle_travel_time_s"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn the_congested_policys_fresh_seed_figures_are_reproduced_from_the_committed_files() {
    let f = "docs/results/congested-aoi-base/fresh-2001-2015";
    let o = paired(&[
        format!("pol={f}/congested-policy-2001-2015.json"),
        format!("oracle={f}/oracle+round-robin-2001-2015.json"),
        "--".into(),
        "pol,oracle".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("340.60 ± 38.63"), "{out}");
    assert!(
        out.contains("pol − oracle: +7.49 ± 43.02 s (+2.2%)"),
        "{out}"
    );
    let results = results_md();
    assert!(
        results.contains("+7.5 ± 43.0 s paired, +2.2%"),
        "the 15-seed difference"
    );
    // Without seed 2003, where every analytic router strands 23 CVs.
    let pol = per_seed_tt(&format!("{f}/congested-policy-2001-2015.json"));
    let oracle = per_seed_tt(&format!("{f}/oracle+round-robin-2001-2015.json"));
    let d: Vec<f64> = pol
        .iter()
        .filter(|(s, _)| **s != 2003)
        .map(|(s, t)| t - oracle[s])
        .collect();
    assert_eq!(d.len(), 14);
    let mean = d.iter().sum::<f64>() / 14.0;
    assert!((mean - -8.86).abs() < 0.005, "{mean}");
    assert!(
        results.contains("(−8.9 ± 27.0 s paired)"),
        "the 14-seed difference"
    );
}
