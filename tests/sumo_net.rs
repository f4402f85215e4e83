//! SUMO networks in (issue #26 §2): networks made by SUMO's own `netgenerate` (grid, spider,
//! random) and the real city networks SUMO ships are read natively, `agdrp network import`
//! writes them as JSON, and a scenario runs on either the same way; one-way streets and
//! junctions of any degree are held, and a learned policy whose 4-way action cannot act on
//! such a network refuses it naming the junction.

mod common;

use std::path::{Path, PathBuf};

use common::agdrp;

fn scenario(dir: &Path, name: &str, network: &Path) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "name = \"{name}\"\nseed = 3\nmax_steps = 20000\n[network]\nfile = \"{}\"\n\
             [fleet]\nvehicles = 30\n[radio]\nrbs = 8\n",
            network.display()
        ),
    )
    .unwrap();
    p
}

fn simulate(scenario: &Path) -> serde_json::Value {
    let o = agdrp(&[
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--router",
        "travel-time",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_netgenerate_grid_imports_and_runs_the_same_from_xml_gzip_and_json() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let xml = dir.path().join("grid.net.xml");
    let gz = dir.path().join("grid.net.xml.gz");
    sumo.netgenerate(
        &xml,
        &[
            "--grid",
            "--grid.number",
            "4",
            "--grid.length",
            "200",
            "--default.lanenumber",
            "2",
        ],
    );
    sumo.netgenerate(
        &gz,
        &[
            "--grid",
            "--grid.number",
            "4",
            "--grid.length",
            "200",
            "--default.lanenumber",
            "2",
        ],
    );
    let (json, log) = import(&xml, dir.path(), "grid");
    assert!(
        log.contains("16 intersections, 24 roads (0 one-way) from 48 SUMO edges"),
        "{log}"
    );

    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let roads = doc["roads"].as_array().unwrap();
    assert_eq!(roads.len(), 24);
    for r in roads {
        // 200 m blocks less the junctions' extent; two lanes of the default 4 per lane.
        let len = r["length_m"].as_f64().unwrap();
        assert!((150.0..=200.0).contains(&len), "{r}");
        assert_eq!(r["capacity"].as_f64(), Some(8.0), "{r}");
        // netgenerate's default speed, 13.89 m/s.
        assert!(
            (r["free_flow_s"].as_f64().unwrap() - len / 13.89).abs() < 1e-6,
            "{r}"
        );
    }
    let a = simulate(&scenario(dir.path(), "from-xml", &xml));
    let b = simulate(&scenario(dir.path(), "from-gz", &gz));
    let c = simulate(&scenario(dir.path(), "from-json", &json));
    assert_eq!(a["arrived"], 30, "{a}");
    for k in [
        "arrived",
        "steps",
        "mean_vehicle_travel_time_s",
        "mean_aoi_slots",
    ] {
        assert_eq!(a[k], b[k], "{k}: xml against gzip");
        assert_eq!(a[k], c[k], "{k}: xml against its JSON import");
    }
}

/// Imports `net` as JSON, checking the import's summary line; the JSON's path and the log.
fn import(net: &Path, dir: &Path, name: &str) -> (PathBuf, String) {
    let out = dir.join(format!("{name}.json"));
    let o = agdrp(&[
        "network",
        "import",
        net.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{name}: {log}");
    assert!(log.contains(" intersections, "), "{name}: {log}");
    (out, log)
}

/// `agdrp simulate --json` of `scenario` with the shipped policy `policies/NAME.safetensors`.
fn simulate_shipped(scenario: &Path, name: &str) -> std::process::Output {
    let policy = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("policies/{name}.safetensors"));
    agdrp(&[
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--policy",
        policy.to_str().unwrap(),
        "--json",
    ])
}

/// The scenario runs on the network and on its JSON import alike, every trip arriving; the
/// shipped per-vehicle policy refuses it if its junctions do not fit the 4-way action, and the
/// shipped per-link policy brings every trip home on it.
fn runs_from_xml_and_json(dir: &Path, name: &str, net: &Path) -> (serde_json::Value, String) {
    let (json, log) = import(net, dir, name);
    let sc = scenario(dir, name, net);
    let a = simulate(&sc);
    let b = simulate(&scenario(dir, &format!("{name}-json"), &json));
    assert_eq!(a["arrived"], 30, "{name}: {a}");
    for k in ["steps", "mean_vehicle_travel_time_s", "mean_aoi_slots"] {
        assert_eq!(a[k], b[k], "{name} {k}: xml against its JSON import");
    }
    let o = simulate_shipped(&sc, "sac-agdrp-per-vehicle-paper");
    let e = String::from_utf8_lossy(&o.stderr);
    if log.contains("4-way action cannot act") {
        assert!(!o.status.success(), "{name}: the learned policy ran");
        assert!(
            e.contains("intersection \"") && e.contains("compass direction"),
            "{name}: {e}"
        );
    } else {
        assert!(o.status.success(), "{name}: {e}");
    }
    // The per-link policy acts on any junction (issue #26 §1): every trip arrives.
    let o = simulate_shipped(&sc, "sac-agdrp-per-link-paper");
    assert!(
        o.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let l: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(l["arrived"], 30, "{name}: the per-link policy: {l}");
    (a, log)
}

#[test]
fn spider_and_random_networks_run_with_their_junctions_of_any_degree() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    for (name, args) in [
        ("spider", vec!["--spider", "--spider.arm-number", "6"]),
        (
            "random",
            vec!["--rand", "--seed", "3", "--rand.iterations", "40"],
        ),
    ] {
        let net = dir.path().join(format!("{name}.net.xml"));
        sumo.netgenerate(&net, &args);
        let (_, log) = runs_from_xml_and_json(dir.path(), name, &net);
        if name == "spider" {
            // Its centre has six arms: the 4-way action cannot act there.
            assert!(log.contains("4-way action cannot act"), "{log}");
        }
    }
    // Not a network at all.
    let bad = dir.path().join("bad.net.xml");
    std::fs::write(&bad, "<routes/>").unwrap();
    let o = agdrp(&[
        "network",
        "import",
        bad.to_str().unwrap(),
        "--out",
        dir.path().join("x.json").to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("<routes>"), "{e}");
}

#[test]
fn the_real_city_networks_sumo_ships_import_with_their_one_way_streets_and_run() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let game = sumo.home.join("tools/game");
    let (mut one_way, mut banned) = (0, 0);
    // OpenStreetMap conversions (DRT: 363 intersections after the import) and hand-built ones.
    for (name, file) in [
        ("drt", "DRT/osm.net.xml"),
        ("a10kw", "A10KW/osm.net.xml"),
        ("bs3d", "bs3d/bs.net.xml"),
        ("ingolstadt", "fkk_in/ingolstadt.net.xml.gz"),
    ] {
        let net = game.join(file);
        assert!(net.exists(), "SUMO's package lacks {}", net.display());
        let (json, log) = import(&net, dir.path(), name);
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let roads = doc["roads"].as_array().unwrap();
        let n = roads.iter().filter(|r| r["oneway"] == true).count();
        assert!(log.contains(&format!("({n} one-way)")), "{name}: {log}");
        one_way += n;
        // Turns SUMO has no connection for are banned; the simulator refuses a banned turn, so
        // a run that completes never took one.
        banned += doc["banned_turns"].as_array().map_or(0, Vec::len);
        let (run, _) = runs_from_xml_and_json(dir.path(), name, &net);
        assert!(
            run["mean_vehicle_travel_time_s"].as_f64().unwrap() > 0.0,
            "{name}: {run}"
        );
    }
    assert!(one_way > 100, "one-way streets: {one_way}");
    assert!(banned > 10, "banned turns: {banned}");
}
