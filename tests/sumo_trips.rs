//! SUMO's trips in, SUMO's tripinfo out (issue #26 §3): a scenario whose demand is a
//! `randomTrips.py` trip file runs every trip in agdrp's own simulator on the imported
//! network, writes a `<tripinfo>` per trip that SUMO's schema validates and sumolib reads, and
//! `scripts/sumo-vs-model` compares it with SUMO's run of the same trips, trip by trip.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use common::agdrp;

/// A 3×3 netgenerate grid and a minute of randomTrips trips between its junctions.
fn grid_and_trips(sumo: &common::sumo::Sumo, dir: &Path) -> (PathBuf, PathBuf) {
    let net = dir.join("grid.net.xml");
    let trips = dir.join("grid.trips.xml");
    sumo.netgenerate(
        &net,
        &["--grid", "--grid.number", "3", "--grid.length", "200"],
    );
    sumo.tool(
        dir,
        "randomTrips.py",
        &[
            "-n",
            net.to_str().unwrap(),
            "-e",
            "60",
            "-p",
            "1.5",
            "--seed",
            "4",
            "--junction-taz",
            "-o",
            trips.to_str().unwrap(),
        ],
    );
    (net, trips)
}

fn scenario(dir: &Path, net: &Path, trips: &Path) -> PathBuf {
    let p = dir.join("trips.toml");
    std::fs::write(
        &p,
        format!(
            "name = \"sumo-trips\"\nmax_steps = 50000\n[network]\nfile = \"{}\"\n\
             [fleet]\nvehicles = 0\n[radio]\nrbs = 4\n[demand]\ntrips = \"{}\"\n",
            net.display(),
            trips.display()
        ),
    )
    .unwrap();
    p
}

fn ids(text: &str, element: &str) -> Vec<String> {
    let open = format!("<{element} ");
    text.lines()
        .map(str::trim)
        .filter(|l| l.starts_with(&open))
        .map(|l| common::sumo::attrs(l)["id"].clone())
        .collect()
}

#[test]
fn every_trip_of_a_sumo_trip_file_runs_and_is_written_as_tripinfo_that_sumo_validates() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let (net, trips) = grid_and_trips(&sumo, dir.path());
    let sc = scenario(dir.path(), &net, &trips);
    let (info, fcd) = (
        dir.path().join("run.tripinfo.xml"),
        dir.path().join("run.fcd.xml"),
    );
    let o = agdrp(&[
        "simulate",
        "--scenario",
        sc.to_str().unwrap(),
        "--router",
        "travel-time",
        "--json",
        "--tripinfo",
        info.to_str().unwrap(),
        "--fcd",
        fcd.to_str().unwrap(),
        "--fcd-period",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();

    let want: BTreeSet<String> = ids(&std::fs::read_to_string(&trips).unwrap(), "trip")
        .into_iter()
        .collect();
    assert!(want.len() >= 30, "randomTrips made {} trips", want.len());
    assert_eq!(
        run["vehicles"].as_u64(),
        Some(want.len() as u64),
        "no fleet: the trips alone"
    );
    assert_eq!(run["arrived"].as_u64(), Some(want.len() as u64));

    if let Some(e) = sumo.schema_errors(&info, "tripinfo_file.xsd") {
        panic!("not valid against SUMO's tripinfo_file.xsd: {e}");
    }
    let text = std::fs::read_to_string(&info).unwrap();
    let got = ids(&text, "tripinfo");
    assert_eq!(got.len(), want.len(), "one tripinfo per trip");
    assert_eq!(got.iter().cloned().collect::<BTreeSet<_>>(), want);

    // Each trip leaves no earlier than its depart, and the durations are the run's figure.
    let departs: std::collections::BTreeMap<String, f64> = std::fs::read_to_string(&trips)
        .unwrap()
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("<trip "))
        .map(|l| {
            let a = common::sumo::attrs(l);
            (a["id"].clone(), a["depart"].parse().unwrap())
        })
        .collect();
    let mut total = 0.0;
    for line in text
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("<tripinfo "))
    {
        let a = common::sumo::attrs(line);
        let num = |k: &str| a[k].parse::<f64>().unwrap();
        assert!(num("depart") + 1e-6 >= departs[&a["id"]], "{line}");
        let delay = num("depart") - departs[&a["id"]];
        assert!((num("departDelay") - delay).abs() < 0.11, "{line}");
        assert!(
            (num("arrival") - num("depart") - num("duration")).abs() < 0.011,
            "{line}"
        );
        assert!(num("routeLength") > 0.0 && num("timeLoss") >= 0.0, "{line}");
        assert!(num("timeLoss") <= num("duration"), "{line}");
        total += num("duration");
    }
    let mean = run["mean_vehicle_travel_time_s"].as_f64().unwrap();
    assert!((total / got.len() as f64 - mean).abs() < 0.01, "{mean}");

    // SUMO's own reader takes it, and the FCD names the same trips.
    let read = sumo.python(
        "import sys, sumolib\n\
         print(len(list(sumolib.output.parse_fast(sys.argv[1], 'tripinfo', ['id', 'duration']))))",
        &[info.to_str().unwrap()],
    );
    assert_eq!(read.trim(), got.len().to_string());
    let fcd_ids: BTreeSet<String> = ids(&std::fs::read_to_string(&fcd).unwrap(), "vehicle")
        .into_iter()
        .collect();
    assert_eq!(fcd_ids, want, "FCD names each trip by its id");
}

#[test]
fn the_same_trip_file_gives_the_same_run() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let (net, trips) = grid_and_trips(&sumo, dir.path());
    let sc = scenario(dir.path(), &net, &trips);
    let run = |out: &Path| {
        let o = agdrp(&[
            "simulate",
            "--scenario",
            sc.to_str().unwrap(),
            "--tripinfo",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(out).unwrap()
    };
    let (a, b) = (dir.path().join("a.xml"), dir.path().join("b.xml"));
    assert_eq!(run(&a), run(&b));
}

#[test]
fn a_trip_file_naming_a_junction_the_network_lacks_is_refused_by_name() {
    let sumo = common::sumo::sumo();
    let dir = tempfile::tempdir().unwrap();
    let (net, _) = grid_and_trips(&sumo, dir.path());
    let bad = dir.path().join("bad.trips.xml");
    std::fs::write(
        &bad,
        "<routes>\n<trip id=\"t9\" depart=\"0\" fromJunction=\"A0\" toJunction=\"Z9\"/>\n</routes>\n",
    )
    .unwrap();
    let sc = scenario(dir.path(), &net, &bad);
    let o = agdrp(&["simulate", "--scenario", sc.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.trips.xml") && err.contains("trip \"t9\": junction \"Z9\""),
        "{err}"
    );
}

#[test]
fn sumo_vs_model_compares_sumo_and_agdrp_on_the_same_trips() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cmp");
    let o = std::process::Command::new(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/sumo-vs-model"),
    )
    .arg(&out)
    .arg("2")
    .env("AGDRP_BIN", env!("CARGO_BIN_EXE_agdrp"))
    .env("GRID", "3")
    .env("END", "60")
    .env("SEEDS", "1 2")
    .env("CRUISE", "1 0.8")
    .output()
    .expect("run scripts/sumo-vs-model");
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stderr),
        String::from_utf8_lossy(&o.stdout)
    );
    let rows: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2, "one row per cruise speed");
    for r in rows {
        let seeds = r["seeds"].as_array().unwrap();
        assert_eq!(seeds.len(), 2);
        for s in seeds {
            assert!(s["trips"].as_u64().unwrap() >= 15, "{s}");
            assert_eq!(s["sumo_only"].as_u64(), Some(0), "{s}");
            assert_eq!(s["agdrp_only"].as_u64(), Some(0), "{s}");
        }
        let ratio = r["ratio"].as_f64().unwrap();
        assert!((0.5..2.0).contains(&ratio), "{r}");
        // Per road, over the roads both runs traversed often enough to compare.
        let road = r["road_ratio"].as_f64().expect("roads compared");
        assert!((0.5..2.0).contains(&road), "{r}");
    }
    // Slower cruising is slower in agdrp's model; SUMO's figure does not depend on it.
    assert!(rows[1]["agdrp_mean_s"].as_f64() > rows[0]["agdrp_mean_s"].as_f64());
    assert_eq!(rows[0]["sumo_mean_s"], rows[1]["sumo_mean_s"]);
}
