//! docs/RESULTS.md's "A critic per head" and "Picking the checkpoint on held-out seeds"
//! tables are `scripts/paired.py` over the evaluation outputs committed under docs/results/:
//! these tests re-derive the route-critic rows, the episode-20 checkpoint figures, each run's
//! selected checkpoint (with the library's own rule) and the runs trained with the selection
//! on, so a changed file, script or number cannot go unnoticed.

mod common;

use common::results::{figures_in_both, paired, results_md, test_eval, SEL};
use std::path::Path;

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
