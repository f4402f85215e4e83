//! Floating car data out (issue #26 §4): `agdrp simulate --fcd` writes SUMO's FCD format,
//! valid against SUMO's own `fcd_file.xsd`, read by SUMO's `traceExporter.py`, and true to
//! the run: every journey one id, every position on its link, timesteps at the period.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use common::agdrp;

/// A 2×3 grid (blocks 433 × 250 m) with 6 CVs at t = 0, more entering for a minute, and an
/// incident: ids are reused by later journeys and some CVs crawl.
const SCENARIO: &str = r#"name = "fcd"
seed = 7
max_steps = 5000
[network]
rows = 2
cols = 3
[fleet]
vehicles = 6
[radio]
rbs = 2
[demand]
per_hour = 1800
until_s = 60
[[incident]]
road = "r0c0-r0c1"
at_s = 0
for_s = 120
capacity_factor = 0.1
"#;

fn xy(name: &str) -> (f64, f64) {
    // rRcC: column C at x = 433·C, row R at y = 250·R (the Annex A grid's default blocks).
    let (r, c) = name[1..].split_once('c').expect("rRcC");
    (
        c.parse::<f64>().unwrap() * 433.0,
        r.parse::<f64>().unwrap() * 250.0,
    )
}

#[test]
fn simulate_writes_fcd_that_sumo_validates_and_that_matches_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("fcd.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let fcd = dir.path().join("run.fcd.xml");
    let o = agdrp(&[
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--router",
        "travel-time",
        "--json",
        "--fcd",
        fcd.to_str().unwrap(),
        "--fcd-period",
        "0.5",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let arrived = run["arrived"].as_u64().unwrap();
    assert!(arrived > 6, "demand added journeys: {arrived}");

    let sumo = common::sumo::sumo();
    if let Some(e) = sumo.schema_errors(&fcd, "fcd_file.xsd") {
        panic!("not valid against SUMO's fcd_file.xsd: {e}");
    }

    let text = std::fs::read_to_string(&fcd).unwrap();
    let (mut times, mut ids) = (Vec::new(), BTreeSet::new());
    let mut step_ids = BTreeSet::new();
    let mut last: BTreeMap<String, (String, f64)> = BTreeMap::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with("<timestep") {
            times.push(common::sumo::attrs(line)["time"].parse::<f64>().unwrap());
            step_ids.clear();
        } else if line.starts_with("<vehicle") {
            let a = common::sumo::attrs(line);
            let id = a["id"].clone();
            assert!(step_ids.insert(id.clone()), "{id} twice in one timestep");
            ids.insert(id.clone());
            let (x, y, speed) = (
                a["x"].parse::<f64>().unwrap(),
                a["y"].parse::<f64>().unwrap(),
                a["speed"].parse::<f64>().unwrap(),
            );
            assert!((0.0..=10.0 + 1e-9).contains(&speed), "{line}");
            if let Some(edge) = a.get("edge") {
                assert_eq!(a["lane"], format!("{edge}_0"));
                let (from, to) = edge.split_once("->").expect("FROM->TO");
                let ((x0, y0), (x1, y1)) = (xy(from), xy(to));
                let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
                let pos = a["pos"].parse::<f64>().unwrap();
                assert!(pos <= len + 0.01, "{line}");
                let (ex, ey) = (x0 + (x1 - x0) * pos / len, y0 + (y1 - y0) * pos / len);
                assert!(
                    (x - ex).abs() < 0.02 && (y - ey).abs() < 0.02,
                    "{line}: off its link"
                );
                // Along one link a journey only moves forwards.
                if let Some((e, p)) = last.get(&id) {
                    if e == edge {
                        assert!(pos >= *p, "{line}: went back from {p}");
                    }
                }
                last.insert(id, (edge.clone(), pos));
            } else {
                let (cx, cy) = ((x / 433.0).round() * 433.0, (y / 250.0).round() * 250.0);
                assert!(
                    (x - cx).abs() < 0.01 && (y - cy).abs() < 0.01,
                    "{line}: not at an intersection"
                );
                assert_eq!(speed, 0.0, "{line}");
            }
        }
    }
    // A timestep every 0.5 s (5 slots of 100 ms) from 0 to the end of the run.
    for (k, t) in times.iter().enumerate() {
        assert!((t - 0.5 * k as f64).abs() < 1e-6, "timestep {k} at {t}");
    }
    let end = run["steps"].as_f64().unwrap() * 0.1;
    assert!(
        *times.last().unwrap() > end - 0.5 - 1e-6,
        "last {} of {end}",
        times.last().unwrap()
    );
    // One id per journey: the run ends with the cell empty, so every journey arrived.
    assert_eq!(ids.len() as u64, arrived, "ids: {ids:?}");
    assert!(
        ids.iter().any(|i| i.contains('.')),
        "a reused slot gets a new journey id"
    );

    // SUMO's own converter reads it: one OMNeT++ node per journey.
    let omnet = dir.path().join("run.omnet.xml");
    sumo.tool(
        dir.path(),
        "traceExporter.py",
        &[
            "--fcd-input",
            fcd.to_str().unwrap(),
            "--omnet-output",
            omnet.to_str().unwrap(),
        ],
    );
    let o = std::fs::read_to_string(&omnet).unwrap();
    let nodes: BTreeSet<&str> = o
        .split("<nodeid>")
        .skip(1)
        .filter_map(|r| r.split('<').next())
        .collect();
    assert_eq!(
        nodes.len(),
        ids.len(),
        "traceExporter's nodes against the FCD's journeys"
    );

    // And SUMO's trajectory plotter draws it.
    let png = dir.path().join("trajectories.png");
    sumo.tool(
        dir.path(),
        "plot_trajectories.py",
        &[
            fcd.to_str().unwrap(),
            "-t",
            "xy",
            "-o",
            png.to_str().unwrap(),
        ],
    );
    assert!(
        std::fs::metadata(&png)
            .map(|m| m.len() > 1000)
            .unwrap_or(false),
        "no plot"
    );
}

#[test]
fn an_fcd_period_that_is_not_whole_slots_is_refused_by_name_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let fcd = dir.path().join("x.xml");
    for bad in ["0.15", "0", "-1", "nan"] {
        let period = format!("--fcd-period={bad}");
        let o = agdrp(&[
            "simulate",
            "--scenario",
            "tiny",
            "--fcd",
            fcd.to_str().unwrap(),
            &period,
        ]);
        assert!(!o.status.success(), "--fcd-period {bad} accepted");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("--fcd-period"), "{bad}: {e}");
        assert!(!Path::new(&fcd).exists(), "{bad}: a file was written");
    }
}
