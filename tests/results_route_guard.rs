//! docs/RESULTS.md's "Time to the targets on `paper`" and "A guard against circling" figures
//! are `scripts/paired.py` over the evaluation outputs (and training metrics) committed under
//! docs/results/: these tests re-derive the `paper` time-to-quality figures, the guarded
//! checkpoints and shipped policies, and the `congested` runs trained with the route guard
//! (the guard table's every number), so a changed file, script or number cannot go unnoticed.

mod common;

use common::results::{figures_in_both, paired, results_md, test_eval, G, SEL};
use std::path::Path;

const Q: &str = "docs/results/paper-time-to-quality";
const RG: &str = "docs/results/route-guard";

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
