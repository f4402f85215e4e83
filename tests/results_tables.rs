//! docs/RESULTS.md's multi-run tables are `scripts/paired.py` over the evaluation outputs
//! committed under docs/results/: these tests re-derive one published row and one paired
//! difference from those files, so a changed file, script or number cannot go unnoticed.

mod common;

use std::path::Path;
use std::process::{Command, Output};

const M: &str = "docs/results/congested-more-seeds";
const S: &str = "docs/results/congested/summary.json";

fn paired(args: &[String]) -> Output {
    Command::new("python3")
        .arg("scripts/paired.py")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("python3 runs scripts/paired.py")
}

/// docs/RESULTS.md as committed.
fn results_md() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/RESULTS.md"))
        .expect("docs/RESULTS.md")
}

/// Each `(fig, text)`: `fig` is in `scripts/paired.py`'s output `out` and `text` in RESULTS.md.
fn figures_in_both(out: &str, results: &str, pairs: &[(&str, &str)]) {
    for (fig, text) in pairs {
        assert!(out.contains(fig), "{fig} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
}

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

const G: &str = "docs/results/gap-decomposition";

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

#[test]
fn the_route_critic_table_and_the_checkpoint_figures_are_reproduced_from_the_committed_files() {
    let p = "docs/results/congested-aoi-base";
    let r = "docs/results/congested-route-critic";
    let o = paired(&[
        format!("rc1={r}/sac-agdrp-rc-w3-s1-eval-1001-1015.json"),
        format!("rc101={r}/sac-agdrp-rc-w3-s101-eval-1001-1015.json"),
        format!("rc201={r}/sac-agdrp-rc-w3-s201-eval-1001-1015.json"),
        format!("rc301={r}/sac-agdrp-rc-w3-s301-eval-1001-1015.json"),
        format!("a301={r}/sac-agdrp-w3-s301-eval-1001-1015.json"),
        format!("t301={r}/sac-travel-time-w3-s301-eval-1001-1015.json"),
        format!("a1={p}/sac-agdrp-w3-s1-eval-1001-1015.json"),
        format!("a101={p}/sac-agdrp-w3-s101-eval-1001-1015.json"),
        format!("a201={p}/sac-agdrp-w3-s201-eval-1001-1015.json"),
        format!("t1={p}/sac-travel-time-w3-s1-eval-1001-1015.json"),
        format!("t101={p}/sac-travel-time-w3-s101-eval-1001-1015.json"),
        format!("t201={p}/sac-travel-time-w3-s201-eval-1001-1015.json"),
        format!("e1={r}/checkpoints/sac-agdrp-w3-s1-ep20-eval-1001-1015.json"),
        format!("e101={r}/checkpoints/sac-agdrp-w3-s101-ep20-eval-1001-1015.json"),
        "oracle=docs/results/gap-decomposition/congested-oracle.json".to_string(),
        "--".into(),
        "rc1,a1".into(),
        "rc101,a101".into(),
        "rc201,a201".into(),
        "rc1,t1".into(),
        "rc101,t101".into(),
        "rc201,t201".into(),
        "rc101,oracle".into(),
        "rc301,a301".into(),
        "rc301,t301".into(),
        "a301,t301".into(),
        "e1,a1".into(),
        "e101,a101".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = results_md();
    for (row, text) in [
        ("379.44 ± 63.56", "| 379.44 ± 63.56 / 100% "),
        ("345.23 ± 46.47", "| 345.23 ± 46.47 / 100% "),
        ("355.09 ± 46.23", "| 355.09 ± 46.23 / 100% "),
        ("340.07 ± 43.15", "| 340.07 ± 43.15 / 100% "),
        ("360.68 ± 36.29", "SAC-AGDRP 360.68 ± 36.29 s"),
        ("354.58 ± 37.42", "SAC-travel-time 354.58 ±"),
        ("433.07 ± 54.55", "seed 1 433.07 ± 54.55 s"),
        ("368.61 ± 49.41", "368.61 ± 49.41 s"),
    ] {
        assert!(out.contains(row), "{row} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
    for (pair, text) in [
        ("rc1 − a1: -16.41 ± 61.88 s", "| −16.4 ± 61.9 s (9 of 15) |"),
        (
            "rc101 − a101: -49.08 ± 32.32 s",
            "| −49.1 ± 32.3 s (12 of 15) |",
        ),
        (
            "rc201 − a201: +30.27 ± 35.93 s",
            "| +30.3 ± 35.9 s (6 of 15) |",
        ),
        ("rc1 − t1: +43.88 ± 57.23 s", "| +43.9 ± 57.2 s (4 of 15) |"),
        (
            "rc101 − t101: -20.55 ± 20.91 s",
            "| −20.6 ± 20.9 s (11 of 15) |",
        ),
        (
            "rc201 − t201: -2.08 ± 21.61 s",
            "| −2.1 ± 21.6 s (7 of 15) |",
        ),
        ("rc101 − oracle: +0.75 ± 14.48 s", "+0.8 ± 14.5"),
        (
            "rc301 − a301: -20.61 ± 37.99 s",
            "| −20.6 ± 38.0 s (9 of 15) |",
        ),
        (
            "rc301 − t301: -14.51 ± 44.74 s",
            "| −14.5 ± 44.7 s (9 of 15) |",
        ),
        (
            "a301 − t301: +6.10 ± 41.87 s",
            "AGDRP − travel-time +6.1 ± 41.9 s",
        ),
        ("e1 − a1: +37.22 ± 26.16 s", "+37.2 ± 26.2 s"),
        ("e101 − a101: -25.70 ± 24.63 s", "−25.7 ± 24.6 s"),
    ] {
        assert!(out.contains(pair), "{pair} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
}

#[test]
fn the_route_critic_runs_episode_20_figures_are_reproduced_from_the_committed_files() {
    let c = "docs/results/congested-route-critic/checkpoints";
    let mut args = Vec::new();
    for s in [1, 101, 201, 301] {
        args.push(format!(
            "e{s}={c}/sac-agdrp-rc-w3-s{s}-ep20-eval-1001-1015.json"
        ));
        args.push(format!(
            "t{s}={c}/sac-travel-time-w3-s{s}-ep20-eval-1001-1015.json"
        ));
    }
    args.push("--".into());
    args.extend(["e1,t1", "e101,t101", "e201,t201", "e301,t301"].map(String::from));
    let o = paired(&args);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = results_md();
    for tt in [
        "379.26", "339.93", "413.93", "377.78", "393.94", "361.67", "365.80", "335.49",
    ] {
        assert!(out.contains(&format!("{tt} ±")), "{tt} in {out}");
        assert!(results.contains(tt), "{tt} in RESULTS.md");
    }
    for (pair, text) in [
        ("e1 − t1: -14.67 ± 41.66 s", "−14.7 ± 41.7"),
        ("e101 − t101: -21.74 ± 24.64 s", "−21.7 ± 24.6"),
        ("e201 − t201: +48.13 ± 51.85 s", "+48.1 ± 51.9"),
        ("e301 − t301: +42.28 ± 52.22 s", "+42.3 ± 52.2"),
    ] {
        assert!(out.contains(pair), "{pair} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
}

/// The episode a committed `docs/results/congested-selection/{run}-selection.json` picks by
/// `metric`, re-derived with the library's own rule.
fn selected(run: &str, metric: agdrp::agent::spec::SelectMetric) -> u64 {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("{SEL}/{run}-selection.json"));
    let text = std::fs::read_to_string(&path).expect("selection file");
    let mut s: agdrp::agent::select::Selection = serde_json::from_str(&text).expect("selection");
    s.metric = metric;
    s.pick().expect("an evaluation").episode
}

/// The committed test-seed evaluation of `run`'s checkpoint `episode` (20 or 24).
fn test_eval(run: &str, episode: u64) -> String {
    let (p, r) = (
        "docs/results/congested-aoi-base",
        "docs/results/congested-route-critic",
    );
    match episode {
        20 => format!("{r}/checkpoints/{run}-ep20-eval-1001-1015.json"),
        24 if run.contains("-rc-") || run.ends_with("-s301") => {
            format!("{r}/{run}-eval-1001-1015.json")
        }
        24 => format!("{p}/{run}-eval-1001-1015.json"),
        e => panic!("{run}: no test evaluation of episode {e}"),
    }
}

#[test]
fn the_checkpoint_selection_table_is_reproduced_from_the_committed_files() {
    use agdrp::agent::spec::SelectMetric::{Return, TravelTime};
    let seeds = [1, 101, 201, 301];
    let arms = [
        ("rc", "sac-agdrp-rc-w3", [24, 24, 24, 24]),
        ("t", "sac-travel-time-w3", [24, 20, 20, 20]),
        ("a", "sac-agdrp-w3", [24, 20, 24, 24]),
    ];
    let mut args = Vec::new();
    for (label, prefix, picks) in arms {
        for (s, want) in seeds.iter().zip(picks) {
            let run = format!("{prefix}-s{s}");
            let got = selected(&run, TravelTime);
            assert_eq!(got, want, "{run} picks episode {got} by travel time");
            args.push(format!("{label}{s}={}", test_eval(&run, got)));
            // By the return the picks are the same but for travel-time seed 201.
            let by_return = selected(&run, Return);
            let same = !(label == "t" && *s == 201);
            assert_eq!(by_return == got, same, "{run} by return: {by_return}");
        }
    }
    let c = "docs/results/congested-route-critic/checkpoints";
    args.push(format!(
        "e301={c}/sac-agdrp-w3-s301-ep20-eval-1001-1015.json"
    ));
    args.push(format!("r201={}", test_eval("sac-travel-time-w3-s201", 24)));
    args.push("--".into());
    for s in seeds {
        args.push(format!("rc{s},t{s}"));
        args.push(format!("a{s},t{s}"));
    }
    args.extend(["e301,a301", "rc201,r201"].map(String::from));
    let o = paired(&args);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = results_md();
    for row in [
        "| 1 | ep 24 → 379.44 | ep 24 → 335.56 | ep 24 → 395.85 |",
        "| 101 | ep 24 → 345.23 | ep 20 → 361.67 | ep 20 → 368.61 |",
        "| 201 | ep 24 → 355.09 | ep 20 → 365.80 | ep 24 → 324.82 |",
        "| 301 | ep 24 → 340.07 | ep 20 → 335.49 | ep 24 → 360.68 |",
    ] {
        assert!(results.contains(row), "{row:?} in RESULTS.md");
        for tt in row.split("→ ").skip(1) {
            let tt = tt.split(' ').next().unwrap();
            assert!(out.contains(&format!("{tt} ±")), "{tt} in {out}");
        }
    }
    for (pair, text) in [
        ("rc1 − t1: +43.88 ± 57.23 s", "| +43.9 ± 57.2 s (4 of 15) |"),
        (
            "rc101 − t101: -16.44 ± 21.93 s",
            "| −16.4 ± 21.9 s (10 of 15) |",
        ),
        (
            "rc201 − t201: -10.71 ± 13.38 s",
            "| −10.7 ± 13.4 s (10 of 15) |",
        ),
        (
            "rc301 − t301: +4.58 ± 23.97 s",
            "| +4.6 ± 24.0 s (8 of 15) |",
        ),
        ("a1 − t1: +60.29", "+60.3, +6.9, −41.0, +25.2 s"),
        ("a101 − t101: +6.94", "+60.3, +6.9"),
        ("a201 − t201: -40.98", "−41.0"),
        ("a301 − t301: +25.18", "+25.2 s (+12.9 s)"),
        ("e301 − a301: -38.89 ± 29.35 s", "−38.9 ± 29.4 s paired"),
        ("rc201 − r201: -2.08 ± 21.61 s", "−2.1 ± 21.6 s"),
    ] {
        assert!(out.contains(pair), "{pair} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
    assert!(out.contains("321.79 ± 23.95"), "{out}");
    assert!(results.contains("321.79 ± 23.95 s"));
}

#[test]
fn the_runs_trained_with_the_selection_on_are_reproduced_from_the_committed_files() {
    use agdrp::agent::spec::SelectMetric::TravelTime;
    let d = SEL;
    for (run, pick) in [
        ("sac-agdrp-rc-s401", 24),
        ("sac-travel-time-s401", 24),
        ("sac-agdrp-rc-s501", 24),
        ("sac-travel-time-s501", 12),
    ] {
        assert_eq!(selected(run, TravelTime), pick, "{run}");
        let cfg: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("{d}/{run}-config.json")),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(
            cfg["select"]["seeds"],
            serde_json::json!([5001, 5002, 5003, 5004, 5005])
        );
        assert_eq!(cfg["checkpoint_every"], 4);
    }
    let o = paired(&[
        format!("rc401={d}/sac-agdrp-rc-s401-best-eval-1001-1015.json"),
        format!("t401={d}/sac-travel-time-s401-best-eval-1001-1015.json"),
        format!("rc501={d}/sac-agdrp-rc-s501-best-eval-1001-1015.json"),
        format!("t501={d}/sac-travel-time-s501-best-eval-1001-1015.json"),
        format!("l501={d}/sac-travel-time-s501-ep24-eval-1001-1015.json"),
        "oracle=docs/results/gap-decomposition/congested-oracle.json".into(),
        "--".into(),
        "rc401,t401".into(),
        "rc501,t501".into(),
        "t501,l501".into(),
        "rc501,l501".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = results_md();
    figures_in_both(
        &out,
        &results,
        &[
            ("333.44 ± 34.55", "333.44 ± 34.55 s (−3.2% from the oracle)"),
            ("326.66 ± 37.83", "326.66 ± 37.83 s (−5.2%)"),
            (
                "rc401 − t401: +6.78 ± 14.17 s",
                "+6.8 ± 14.2 s (lower on 7 of 15)",
            ),
            ("332.52 ± 34.37", "332.52 ± 34.37 s (−3.5%)"),
            ("361.78 ± 48.22", "361.78 ± 48.22 s (+5.0%)"),
            ("354.58 ± 40.98", "354.58 ± 40.98 s on"),
            (
                "rc501 − t501: -29.26 ± 31.72 s",
                "−29.3 ± 31.7 s (lower on 10 of 15)",
            ),
            ("t501 − l501: +7.20 ± 37.37 s", "+7.2 ± 37.4 s"),
            ("rc501 − l501: -22.05 ± 25.37 s", "−22.1 ± 25.4 s"),
        ],
    );
}

const Q: &str = "docs/results/paper-time-to-quality";
const RG: &str = "docs/results/route-guard";
const SEL: &str = "docs/results/congested-selection";

/// The training wall time through `episode` of a committed `metrics.csv` (the sum of its
/// per-episode `wall_s`), in seconds.
fn wall_through(metrics: &str, episode: u64) -> f64 {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(metrics))
        .expect("metrics.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (ep, wall) = (col("episode"), col("wall_s"));
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[ep].parse::<u64>().expect("episode") <= episode)
        .map(|f| f[wall].parse::<f64>().expect("wall_s"))
        .sum()
}

#[test]
fn the_paper_time_to_quality_figures_are_reproduced_from_the_committed_files() {
    use agdrp::agent::spec::SelectMetric::{Return, TravelTime};
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("{Q}/residual-selection.json")),
    )
    .expect("selection file");
    let mut sel: agdrp::agent::select::Selection = serde_json::from_str(&text).expect("selection");
    assert_eq!(sel.pick().expect("a pick").episode, 4);
    sel.metric = Return;
    assert_eq!(sel.pick().expect("a pick").episode, 20);
    sel.metric = TravelTime;
    let stranding: Vec<u64> = sel
        .evaluations
        .iter()
        .filter(|e| e.arrival_rate < 1.0)
        .map(|e| e.episode)
        .collect();
    assert_eq!(
        stranding,
        [6, 10, 16],
        "the selection seeds see the strandings"
    );
    let mut args = vec![
        format!("oracle={Q}/oracle+round-robin-1001-1020.json"),
        format!("tt={Q}/travel-time+round-robin-1001-1020.json"),
        format!("r01={Q}/residual-ep01-eval-1001-1020.json"),
    ];
    for e in (2..=20).step_by(2) {
        for arm in ["residual", "argmax"] {
            let a = &arm[..1];
            args.push(format!("{a}{e:02}={Q}/{arm}-ep{e:02}-eval-1001-1020.json"));
        }
    }
    args.extend(
        [
            "--",
            "r01,oracle",
            "r04,oracle",
            "a08,oracle",
            "a08,tt",
            "a12,oracle",
        ]
        .map(String::from),
    );
    let o = paired(&args);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let results = results_md();
    figures_in_both(
        &out,
        &results,
        &[
            (
                "r01 − oracle: +1.69 ± 2.45 s",
                "131.23 ± 4.90 s (+1.7 ± 2.5 s",
            ),
            (
                "r04 − oracle: +0.05 ± 1.76 s",
                "129.59 ± 4.63 s, +0.05 ± 1.76 s",
            ),
            (
                "a08 − oracle: +3.91 ± 2.03 s",
                "133.45 ± 5.57 s (+3.9 ± 2.0 s",
            ),
            ("a08 − tt: +4.08", "+4.1 s against"),
            (
                "a12 − oracle: +1.46 ± 1.83 s",
                "131.00 ± 4.91 s, +1.5 ± 1.8 s",
            ),
            (
                "| `a02` | 0.66 ± 0.05 | 196.72 ± 34.51 | 48.6 | 0 of 20 |",
                "| 2 | 36 | 130.64 / 100 | 32 | 196.72 / 48.6 |",
            ),
            (
                "| `r06` | 0.27 ± 0.10 | 127.52 ± 5.01 | 97.1 | 9 of 20 |",
                "| 6 | 147 | 127.52 / 97.1 | 122 | 134.01 / 99.4 |",
            ),
        ],
    );
    let r4 = wall_through(&format!("{Q}/residual-metrics.csv"), 4);
    let a8 = wall_through(&format!("{Q}/argmax-metrics.csv"), 8);
    let r20 = wall_through(&format!("{Q}/residual-metrics.csv"), 20);
    let sel_s: f64 = sel.evaluations.iter().map(|e| e.wall_s).sum();
    assert_eq!(
        format!("{r4:.0} {a8:.0} {r20:.0} {sel_s:.0}"),
        "92 164 491 91"
    );
    // The argmax run's selection: episode 12 by either metric, and what it cost.
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("{Q}/argmax-selection.json")),
    )
    .expect("selection file");
    let mut a: agdrp::agent::select::Selection = serde_json::from_str(&text).expect("selection");
    assert_eq!(a.pick().expect("a pick").episode, 12);
    a.metric = Return;
    assert_eq!(a.pick().expect("a pick").episode, 12);
    let walls = |upto: u64| -> f64 {
        a.evaluations
            .iter()
            .filter(|e| e.episode <= upto)
            .map(|e| e.wall_s)
            .sum()
    };
    let (a12, a20) = (
        wall_through(&format!("{Q}/argmax-metrics.csv"), 12),
        wall_through(&format!("{Q}/argmax-metrics.csv"), 20),
    );
    assert_eq!(
        format!(
            "{a12:.0} {:.0} {:.0} {a20:.0} {:.0}",
            walls(12),
            a12 + walls(12),
            walls(20)
        ),
        "249 130 379 453 175"
    );
    for text in [
        "92 s of training",
        "164 s of training",
        "491 s of training and 91 s",
        "from 379 s on (249 s of training and\n  130 s of selection",
        "453 s of training and 175 s",
    ] {
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
}

#[test]
fn the_route_guard_figures_are_reproduced_from_the_committed_files() {
    let mut args = vec![format!("oracle={Q}/oracle+round-robin-1001-1020.json")];
    for e in (2..=20).step_by(2) {
        args.push(format!(
            "g{e:02}={RG}/residual-ep{e:02}-guarded-eval-1001-1020.json"
        ));
    }
    args.extend([
        format!("c={RG}/congested-policy-guarded-eval-1001-1008.json"),
        format!("c={RG}/congested-policy-guarded-eval-1009-1015.json"),
        "s=docs/results/congested-aoi-base/sac-agdrp-w3-s201-eval-1001-1015.json".into(),
        format!("o={G}/congested-oracle.json"),
        "--".into(),
    ]);
    for e in (2..=20).step_by(2) {
        args.push(format!("g{e:02},oracle"));
    }
    for e in (2..=20).step_by(2) {
        args.insert(
            1,
            format!("t{e:02}={RG}/guard-ep{e:02}-eval-1001-1020.json"),
        );
        args.push(format!("t{e:02},oracle"));
    }
    args.insert(1, format!("tt={Q}/travel-time+round-robin-1001-1020.json"));
    args.insert(1, format!("r20={Q}/residual-ep20-eval-1001-1020.json"));
    args.extend(["c,s", "c,o", "t14,tt", "t20,r20"].map(String::from));
    let o = paired(&args);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for e in (2..=20).step_by(2) {
        assert!(
            out.contains(&format!("| `g{e:02}` |")) && out.contains(&format!("g{e:02} − oracle")),
            "{out}"
        );
    }
    assert_eq!(
        out.matches("| 100.0 | 20 of 20 |").count(),
        23,
        "every guarded checkpoint (ten put on at evaluation, ten trained with it), the oracle, travel-time and r20 bring every CV home: {out}"
    );
    let results = results_md();
    figures_in_both(
        &out,
        &results,
        &[
            (
                "g06 − oracle: -0.12",
                "| 6 | 127.52 / 97.1 | 129.42 / 100 | -0.12 |",
            ),
            (
                "g14 − oracle: +2.06",
                "| 14 | 132.05 / 100 | 131.60 / 100 | +2.06 |",
            ),
            ("c − s: +6.09 ± 4.78 s", "+6.1 ± 4.8 s paired, +1.9%"),
            ("c − o: -13.57", "−3.9% from the oracle"),
            ("330.91 ± 40.85", "330.91 ± 40.85 s"),
            (
                "t14 − oracle: -1.80 ± 1.73 s",
                "1.8 ± 1.7 s below the oracle",
            ),
            (
                "t14 − tt: -1.63 ± 1.66 s (-1.3%), lower on 14 of 20",
                "1.6 ± 1.7 s below Dijkstra",
            ),
            (
                "t20 − oracle: -0.42 ± 0.97 s",
                "(−0.4 ± 1.0 s against the oracle)",
            ),
            (
                "t20 − r20: -1.33 ± 1.90 s",
                "1.3 ± 1.9 s below the unguarded",
            ),
            ("127.74 ± 4.34", "| 127.74 |"),
        ],
    );
}

#[test]
fn the_shipped_paper_policy_with_the_route_guard_is_reproduced_from_the_committed_files() {
    let o = paired(&[
        format!("p={RG}/shipped-paper-eval-1001-1020.json"),
        format!("g={RG}/shipped-paper-guarded-eval-1001-1020.json"),
        "--".into(),
        "g,p".into(),
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(out.matches("| 100.0 | 20 of 20 |").count(), 2, "{out}");
    let results = results_md();
    figures_in_both(
        &out,
        &results,
        &[
            (
                "129.20 ± 4.69",
                "129.20 ± 4.69 s against 129.66 ± 4.83 s without",
            ),
            (
                "g − p: -0.46 ± 0.54 s (-0.4%), lower on 3 of 20",
                "faster on 3 (−0.46 ± 0.54 s paired)",
            ),
        ],
    );
    // The unguarded file is the table's shipped row.
    assert!(out.contains("129.66 ± 4.83") && results.contains("| 129.66 ± 4.83 |"));
}

/// The six training seeds of the guarded `congested` runs, and where each seed's unguarded
/// last-checkpoint evaluations are (AGDRP, travel-time).
fn unguarded(seed: u64) -> (String, String) {
    match seed {
        401 | 501 => (
            format!("{SEL}/sac-agdrp-rc-s{seed}-best-eval-1001-1015.json"),
            if seed == 401 {
                format!("{SEL}/sac-travel-time-s401-best-eval-1001-1015.json")
            } else {
                format!("{SEL}/sac-travel-time-s501-ep24-eval-1001-1015.json")
            },
        ),
        s => (
            test_eval(&format!("sac-agdrp-rc-w3-s{s}"), 24),
            test_eval(&format!("sac-travel-time-w3-s{s}"), 24),
        ),
    }
}

/// Every number in `text` (`−` read as a minus sign).
fn numbers(text: &str) -> Vec<f64> {
    text.replace('−', "-")
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+'))
        .filter_map(|t| t.trim_start_matches('+').parse().ok())
        .collect()
}

/// `(mean, 95% half-width, lower on)` of the `a − b` line of `scripts/paired.py`'s output.
fn paired_diff(out: &str, pair: &str) -> [f64; 3] {
    let line = out
        .lines()
        .find(|l| l.starts_with(&format!("{pair}: ")))
        .unwrap_or_else(|| panic!("no {pair} in {out}"));
    let n = numbers(line.split_once(": ").unwrap().1);
    // "-4.85 ± 36.68 s (-1.4%), lower on 9 of 15"
    [n[0], n[1], n[3]]
}

/// Every number of the row `| {label} | …` of a RESULTS.md table (the guard table's seed and
/// mean rows), after the label.
fn table_row(results: &str, label: &str) -> Vec<f64> {
    let row = results
        .lines()
        .find(|l| l.starts_with(&format!("| {label} | ")))
        .unwrap_or_else(|| panic!("no row {label} in RESULTS.md"));
    numbers(row.split_once(&format!("| {label} |")).unwrap().1)
}

#[test]
fn the_congested_runs_trained_with_the_route_guard_are_reproduced_from_the_committed_files() {
    let seeds = [1u64, 101, 201, 301, 401, 501];
    let config = |run: &str| -> serde_json::Value {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("{RG}/congested-{run}-config.json")),
        )
        .expect("config");
        serde_json::from_str(&text).expect("config json")
    };
    for agent in ["sac-agdrp-rc-guard", "sac-travel-time-guard"] {
        let mut base = config(&format!("{agent}-s401"));
        base["agent"]["seed"] = serde_json::Value::Null;
        for s in seeds {
            let mut cfg = config(&format!("{agent}-s{s}"));
            assert_eq!(cfg["route_guard"], "downhill", "{agent} {s}");
            assert!(cfg.get("select").is_none(), "{agent} {s}");
            assert_eq!(cfg["agent"]["seed"], s, "{agent} {s}");
            cfg["agent"]["seed"] = serde_json::Value::Null;
            assert_eq!(cfg, base, "{agent} seed {s}: only the seed differs");
        }
    }
    let g = |run: &str, part: &str| format!("{RG}/congested-{run}-ep24-eval-{part}.json");
    let mut args = vec![
        format!("a401={}", g("sac-agdrp-rc-guard-s401", "1001-1008")),
        format!("a401={}", g("sac-agdrp-rc-guard-s401", "1009-1015")),
        format!("t501={}", g("sac-travel-time-guard-s501", "1001-1008")),
        format!("t501={}", g("sac-travel-time-guard-s501", "1009-1015")),
        format!("e401={RG}/congested-sac-agdrp-rc-s401-ep24-guarded-eval-1001-1008.json"),
        format!("e401={RG}/congested-sac-agdrp-rc-s401-ep24-guarded-eval-1009-1015.json"),
        format!("o={G}/congested-oracle.json"),
    ];
    for s in seeds {
        if s != 401 {
            args.push(format!(
                "a{s}={}",
                g(&format!("sac-agdrp-rc-guard-s{s}"), "1001-1015")
            ));
        }
        if s != 501 {
            args.push(format!(
                "t{s}={}",
                g(&format!("sac-travel-time-guard-s{s}"), "1001-1015")
            ));
        }
        let (ua, ut) = unguarded(s);
        args.extend([format!("ua{s}={ua}"), format!("ut{s}={ut}")]);
    }
    args.push("--".into());
    for s in seeds {
        args.extend([
            format!("a{s},ua{s}"),
            format!("t{s},ut{s}"),
            format!("a{s},t{s}"),
            format!("ua{s},ut{s}"),
        ]);
    }
    args.extend(["a401,o".into(), "e401,ua401".into()]);
    let o = paired(&args);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(out.matches("| 100.0 | 15 of 15 |").count(), 26, "{out}");
    let results = results_md();
    let close = |got: f64, want: f64, what: &str| {
        assert!(
            (got - want).abs() <= 0.051,
            "{what}: RESULTS.md has {got}, the files {want}"
        );
    };
    let ci = |row: &str| -> f64 {
        let md = out
            .lines()
            .find(|l| l.starts_with(&format!("| `{row}` |")))
            .unwrap_or_else(|| panic!("no row {row}"));
        numbers(md.split('|').nth(3).unwrap())[1]
    };
    let mut cols: [Vec<f64>; 4] = Default::default();
    for s in seeds {
        let row = table_row(&results, &s.to_string());
        let (au, tu) = (
            paired_diff(&out, &format!("a{s} − ua{s}")),
            paired_diff(&out, &format!("t{s} − ut{s}")),
        );
        let (at, uu) = (
            paired_diff(&out, &format!("a{s} − t{s}")),
            paired_diff(&out, &format!("ua{s} − ut{s}")),
        );
        let want = [
            tt_mean(&out, &format!("ua{s}")),
            tt_mean(&out, &format!("a{s}")),
            ci(&format!("a{s}")),
            au[0],
            au[1],
            tt_mean(&out, &format!("ut{s}")),
            tt_mean(&out, &format!("t{s}")),
            ci(&format!("t{s}")),
            tu[0],
            tu[1],
            at[0],
            at[1],
            at[2],
            15.0,
            uu[0],
            uu[1],
        ];
        assert_eq!(row.len(), want.len(), "seed {s}: {row:?}");
        for (i, (g, w)) in row.iter().zip(want).enumerate() {
            close(*g, w, &format!("seed {s}, number {i}"));
        }
        for (c, d) in cols.iter_mut().zip([au[0], tu[0], at[0], uu[0]]) {
            c.push(d);
        }
    }
    // The mean row: over the six training seeds, ± the 95% t half-width (5 df: 2.571).
    let over_seeds = |xs: &[f64]| -> (f64, f64) {
        let n = xs.len() as f64;
        let m = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, 2.571 * (var / n).sqrt())
    };
    let avg = |p: &str| {
        seeds
            .iter()
            .map(|s| tt_mean(&out, &format!("{p}{s}")))
            .sum::<f64>()
            / 6.0
    };
    let (au, tu, at, uu) = (
        over_seeds(&cols[0]),
        over_seeds(&cols[1]),
        over_seeds(&cols[2]),
        over_seeds(&cols[3]),
    );
    let want = [
        avg("ua"),
        avg("a"),
        au.0,
        au.1,
        avg("ut"),
        avg("t"),
        tu.0,
        tu.1,
        at.0,
        at.1,
        uu.0,
        uu.1,
    ];
    let row = table_row(&results, "mean");
    assert_eq!(row.len(), want.len(), "mean row: {row:?}");
    for (i, (g, w)) in row.iter().zip(want).enumerate() {
        close(*g, w, &format!("mean row, number {i}"));
    }
    figures_in_both(
        &out,
        &results,
        &[
            (
                "a401 − o: -43.54",
                "significantly in one (seed 401, −44.9 ± 26.5 s)",
            ),
            (
                "e401 − ua401: +6.38 ± 8.22 s",
                "+6.4 ± 8.2 s slower with it",
            ),
        ],
    );
    // Against the oracle, and the AoI both agents reach (the "why").
    let oracle = tt_mean(&out, "o");
    let pct = |x: f64| 100.0 * (x - oracle) / oracle;
    assert_eq!(
        format!("{:.1} {:.1}", pct(avg("a")), pct(avg("t"))),
        "-4.2 -1.4"
    );
    let aoi = |p: &str| {
        seeds
            .iter()
            .map(|s| {
                let md = out
                    .lines()
                    .find(|l| l.starts_with(&format!("| `{p}{s}` |")))
                    .unwrap();
                numbers(md.split('|').nth(2).unwrap())[0]
            })
            .sum::<f64>()
            / 6.0
    };
    assert_eq!(format!("{:.1} {:.1}", aoi("t"), aoi("a")), "14.9 15.4");
    assert!(results.contains("(evaluated above: 14.9 slots on average against\nAGDRP's 15.4)"));
}

/// The mean vehicle travel time of `label`'s Markdown row in `scripts/paired.py`'s output.
fn tt_mean(out: &str, label: &str) -> f64 {
    let row = out
        .lines()
        .find(|l| l.starts_with(&format!("| `{label}` |")))
        .unwrap_or_else(|| panic!("no row {label} in {out}"));
    let tt = row.split('|').nth(3).expect("a travel-time column");
    tt.split('±')
        .next()
        .unwrap()
        .trim()
        .parse()
        .expect("a number")
}
