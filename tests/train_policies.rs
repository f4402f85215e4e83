//! Policy files through `agdrp evaluate` and `agdrp simulate`: bad files and mismatched
//! central policies are clear errors, a TorchScript actor traced in Python acts, the committed
//! policies in `policies/` still load and route home, a learned policy's heads can be
//! replaced by analytic ones, and the route audit changes nothing it audits.

mod common;

use common::train::{agdrp, err, ok, train};
use std::path::Path;
use std::process::Command;

#[test]
fn bad_policy_files_and_mismatched_central_policies_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    train(&dir, "ddpg", "central", "1", &[]);
    let policy = dir.join("policy.safetensors");
    let e = err(agdrp(&[
        "evaluate",
        "--policy",
        policy.to_str().unwrap(),
        "--scenario",
        "paper",
        "--seeds",
        "1",
    ]));
    assert!(e.contains("central policy only fits"), "{e}");
    ok(agdrp(&[
        "evaluate",
        "--policy",
        policy.to_str().unwrap(),
        "--scenario",
        "tiny",
        "--seeds",
        "1",
    ]));
    let bytes = std::fs::read(&policy).unwrap();
    let cut = tmp.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = err(agdrp(&[
        "evaluate",
        "--policy",
        cut.to_str().unwrap(),
        "--scenario",
        "tiny",
        "--seeds",
        "1",
    ]));
    assert!(
        e.contains("corrupt or truncated") && e.contains("cut.safetensors"),
        "{e}"
    );
    let e = err(agdrp(&[
        "evaluate",
        "--policy",
        "nope.safetensors",
        "--scenario",
        "tiny",
    ]));
    assert!(e.contains("nope.safetensors"), "{e}");
    let e = err(agdrp(&[
        "train",
        "--out",
        dir.to_str().unwrap(),
        "--scenario",
        "tiny",
        "--episodes",
        "1",
        "--quiet",
    ]));
    assert!(e.contains("--resume"), "refuses to overwrite a run: {e}");
    // Bad hyperparameters and devices are refused before anything is written.
    let bad: [(&str, [&str; 2], &str); 4] = [
        ("w", ["--route-decoding", "dijkstra"], "dijkstra"),
        ("x", ["--set", "gamma=7"], "gamma"),
        ("y", ["--set", "gama=0.5"], "gama"),
        ("z", ["--device", "tpu"], "tpu"),
    ];
    for (name, flag, needle) in bad {
        let out = tmp.path().join(name);
        let e = err(agdrp(&[
            "train",
            "--out",
            out.to_str().unwrap(),
            flag[0],
            flag[1],
            "--quiet",
        ]));
        assert!(e.contains(needle), "{e}");
        assert!(!out.join("config.json").exists(), "{name}: nothing written");
    }
}

/// A TorchScript actor traced with the bootstrap virtualenv's torch acts through `--policy`.
#[test]
fn a_torchscript_actor_traced_in_python_drives_the_simulator() {
    let py = Command::new("scripts/bootstrap")
        .arg("--print-python")
        .output()
        .expect("bootstrap");
    assert!(py.status.success());
    let python = String::from_utf8(py.stdout).unwrap().trim().to_string();
    let tmp = tempfile::tempdir().unwrap();
    let pt = tmp.path().join("actor.pt");
    let bad = tmp.path().join("bad.pt");
    let script = format!(
        "import torch\n\
         torch.manual_seed(0)\n\
         net = torch.nn.Sequential(torch.nn.Linear(30, 16), torch.nn.ReLU(), torch.nn.Linear(16, 5), torch.nn.Tanh())\n\
         torch.jit.trace(net.eval(), torch.zeros(1, 30)).save({pt:?})\n\
         torch.jit.trace(torch.nn.Linear(30, 3).eval(), torch.zeros(1, 30)).save({bad:?})\n",
        pt = pt.to_str().unwrap(),
        bad = bad.to_str().unwrap()
    );
    let o = Command::new(&python)
        .args(["-c", &script])
        .output()
        .expect("python");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = ok(agdrp(&[
        "simulate",
        "--policy",
        pt.to_str().unwrap(),
        "--scenario",
        "tiny",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["policy"].as_str().unwrap().starts_with("torchscript:"));
    assert!(v["steps"].as_u64().unwrap() > 0);
    let e = err(agdrp(&[
        "simulate",
        "--policy",
        bad.to_str().unwrap(),
        "--scenario",
        "tiny",
    ]));
    assert!(e.contains("per-vehicle contract"), "{e}");
}

/// The policy committed in `policies/` still loads with this code and routes every CV home.
#[test]
fn the_shipped_policy_loads_and_brings_every_paper_vehicle_home() {
    let out = ok(agdrp(&[
        "simulate",
        "--policy",
        "policies/sac-agdrp-per-vehicle-paper.safetensors",
        "--scenario",
        "paper",
        "--seed",
        "1001",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["policy"], "sac-agdrp-per-vehicle");
    assert_eq!(v["arrived"], 40, "{v}");
}

/// The congested policy (docs/RESULTS.md, "A residual on the `aoi-aware` router") is a
/// per-vehicle SAC-AGDRP policy whose next hops correct `aoi-aware` at λ = 8: its file says so,
/// and like every per-vehicle policy it fits another scenario (noted, not refused).
#[test]
fn the_congested_policy_decodes_on_the_aoi_aware_router_and_runs_on_another_scenario() {
    let file = "policies/sac-agdrp-per-vehicle-congested.safetensors";
    let meta = agdrp::agent::policy_file::PolicyFile::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(file),
    )
    .unwrap()
    .meta;
    assert_eq!(meta.scenario, "congested");
    assert_eq!(meta.route_decoding.to_string(), "residual-aoi-aware:8");
    let o = agdrp(&[
        "simulate",
        "--policy",
        file,
        "--scenario",
        "tiny",
        "--seed",
        "1",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    let v: serde_json::Value = serde_json::from_str(&ok(o)).unwrap();
    assert_eq!(v["arrival_rate"], 1.0, "{v}");
    assert!(
        stderr.contains("trained on scenario \"congested\""),
        "{stderr}"
    );
}

#[test]
fn a_learned_policys_routing_or_rb_head_can_be_replaced_by_an_analytic_one() {
    let shipped = "policies/sac-agdrp-per-vehicle-paper.safetensors";
    let eval = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "evaluate",
            "--scenario",
            "tiny",
            "--seeds",
            "1..2",
            "--json",
        ];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok(agdrp(&args))).unwrap()
    };
    let rbs = eval(&["--policy", shipped, "--scheduler", "round-robin"]);
    assert_eq!(rbs["policy"], "sac-agdrp-per-vehicle (RBs: round-robin)");
    assert_eq!(rbs["arrival_rate"], 1.0, "{rbs}");
    // Replacing both heads leaves exactly the analytic policy.
    let both = eval(&[
        "--policy",
        shipped,
        "--router",
        "travel-time",
        "--scheduler",
        "round-robin",
    ]);
    let analytic = eval(&["--policy", "travel-time+round-robin"]);
    assert_eq!(
        both["policy"],
        "sac-agdrp-per-vehicle (routes: travel-time, RBs: round-robin)"
    );
    for s in 0..2 {
        assert_eq!(
            common::episode_record(&both["per_seed"][s]),
            common::episode_record(&analytic["per_seed"][s]),
            "seed {s}"
        );
    }
    let e = err(agdrp(&[
        "evaluate",
        "--policy",
        shipped,
        "--router",
        "nope",
        "--scenario",
        "tiny",
    ]));
    assert!(e.contains("nope") && e.contains("oracle"), "{e}");
}

#[test]
fn the_route_audit_counts_departures_from_dijkstra_and_changes_nothing_else() {
    let eval = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "evaluate",
            "--policy",
            "shortest-free-flow+round-robin",
            "--scenario",
            "paper",
            "--seeds",
            "1..2",
            "--json",
        ];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok(agdrp(&args))).unwrap()
    };
    let audited = eval(&["--route-audit"]);
    let plain = eval(&[]);
    assert!(plain.get("route_audit").is_none());
    assert_eq!(audited["policy"], plain["policy"]);
    for s in 0..2 {
        assert_eq!(
            common::episode_record(&audited["per_seed"][s]),
            common::episode_record(&plain["per_seed"][s]),
            "seed {s}"
        );
    }
    let a = &audited["route_audit"];
    assert_eq!(a["reference"], "travel-time");
    assert_eq!(a["per_seed"].as_array().map(Vec::len), Some(2), "{a}");
    let n = |k: &str| a[k].as_u64().unwrap();
    assert!(
        n("decisions") > 0 && n("deviations") <= n("decisions"),
        "{a}"
    );
    assert_eq!(
        n("decisions"),
        (0..2)
            .map(|s| a["per_seed"][s]["decisions"].as_u64().unwrap())
            .sum::<u64>()
    );
    assert!(
        n("truly_cheaper") + n("truly_dearer") <= n("deviations"),
        "{a}"
    );
}

/// A wheel network (a hub with six spokes, the rim a ring: no compass table) and a 12-CV
/// scenario on it, in `dir`; returns the scenario file.
fn wheel(dir: &Path) -> std::path::PathBuf {
    let mut nodes = vec![r#"{"id": "hub", "x_m": 0, "y_m": 0}"#.to_owned()];
    let mut roads = Vec::new();
    for k in 0..6 {
        let a = (k as f64 * 60.0 + 10.0).to_radians();
        nodes.push(format!(
            r#"{{"id": "rim{k}", "x_m": {:.1}, "y_m": {:.1}}}"#,
            400.0 * a.sin(),
            400.0 * a.cos()
        ));
        roads.push(format!(
            r#"{{"id": "spoke{k}", "from": "hub", "to": "rim{k}", "length_m": 400}}"#
        ));
        roads.push(format!(
            r#"{{"id": "ring{k}", "from": "rim{k}", "to": "rim{}", "length_m": 400, "oneway": true}}"#,
            (k + 1) % 6
        ));
    }
    let json = format!(
        r#"{{"intersections": [{}], "roads": [{}]}}"#,
        nodes.join(", "),
        roads.join(", ")
    );
    std::fs::write(dir.join("wheel.json"), json).unwrap();
    let sc = dir.join("wheel.toml");
    std::fs::write(
        &sc,
        "name = \"wheel\"\n[network]\nfile = \"wheel.json\"\n[fleet]\nvehicles = 12\n[radio]\nrbs = 3\n",
    )
    .unwrap();
    sc
}

#[test]
fn a_per_link_policy_trains_on_a_grid_or_a_six_road_junction_and_brings_every_cv_home_on_both() {
    let tmp = tempfile::tempdir().unwrap();
    let wheel = wheel(tmp.path());
    let on_grid = tmp.path().join("grid");
    train(
        &on_grid,
        "sac",
        "per-link",
        "1",
        &["--route-decoding", "residual"],
    );
    let on_wheel = tmp.path().join("wheel-run");
    let mut args = vec![
        "train",
        "--algo",
        "ddpg",
        "--encoding",
        "per-link",
        "--scenario",
        wheel.to_str().unwrap(),
        "--episodes",
        "1",
        "--steps-per-episode",
        "200",
        "--route-decoding",
        "residual",
        "--mask-idle-directions",
        "--quiet",
        "--device",
        "cpu",
        "--out",
        on_wheel.to_str().unwrap(),
    ];
    args.extend_from_slice(&common::train::SMALL);
    ok(agdrp(&args));
    let cfg = common::train::config_json(&on_wheel);
    assert_eq!(cfg["encoding"], "per-link");
    for policy in [&on_grid, &on_wheel] {
        let policy = policy.join("policy.safetensors");
        for sc in ["tiny", wheel.to_str().unwrap()] {
            let out = ok(agdrp(&[
                "evaluate",
                "--policy",
                policy.to_str().unwrap(),
                "--scenario",
                sc,
                "--seeds",
                "1..2",
                "--route-guard",
                "downhill",
                "--json",
            ]));
            let v: serde_json::Value = serde_json::from_str(&out).unwrap();
            assert_eq!(v["arrival_rate"], 1.0, "{} on {sc}: {v}", policy.display());
        }
    }
}
