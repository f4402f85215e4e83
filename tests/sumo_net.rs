//! SUMO networks in (issue #26 §2, the part the model holds today): networks made by SUMO's
//! own `netgenerate` are read natively, `agdrp network import` writes them as JSON, and a
//! scenario runs on either the same way; networks the model cannot hold yet (junctions of
//! more than four arms, two roads in one compass direction) are refused naming the junction.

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
    let json = dir.path().join("grid.json");
    let o = agdrp(&[
        "network",
        "import",
        xml.to_str().unwrap(),
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(
        log.contains("16 intersections, 24 roads (48 SUMO edges)"),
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

#[test]
fn networks_the_model_cannot_hold_yet_are_refused_naming_the_junction() {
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
        let out = dir.path().join(format!("{name}.json"));
        let o = agdrp(&[
            "network",
            "import",
            net.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{name} imported");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("intersection \"") && e.contains("compass direction"),
            "{name}: {e}"
        );
        assert!(!out.exists(), "{name}: a file was written");
        // A scenario naming it says the same, naming the file.
        let o = agdrp(&[
            "simulate",
            "--scenario",
            scenario(dir.path(), name, &net).to_str().unwrap(),
        ]);
        assert!(!o.status.success());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains(&format!("{name}.net.xml")) && e.contains("compass direction"),
            "{name}: {e}"
        );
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
