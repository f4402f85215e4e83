//! Training, evaluation and policy files end to end through the `agdrp` binary, on `tiny`
//! with small networks so it runs in seconds on CPU.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn agdrp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(args)
        .output()
        .expect("run agdrp")
}

fn ok(o: Output) -> String {
    assert!(
        o.status.success(),
        "stderr:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn err(o: Output) -> String {
    assert!(
        !o.status.success(),
        "should fail; stdout:\n{}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `agdrp train --scenario tiny --quiet EXTRA… --out OUT` fails, its message holds every
/// `want`, and it leaves no run in `out`.
fn train_refused(out: &Path, extra: &[&str], want: &[&str]) {
    let mut args = vec!["train", "--scenario", "tiny", "--quiet"];
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    let e = err(agdrp(&args));
    for w in want {
        assert!(e.contains(w), "{w:?} in {e}");
    }
    assert!(!out.join("config.json").exists(), "nothing written");
}

const SMALL: [&str; 14] = [
    "--set",
    "sac_actor_hidden=[32,32]",
    "--set",
    "sac_critic_hidden=[32,32]",
    "--set",
    "sac_value_hidden=[32]",
    "--set",
    "ddpg_actor_hidden=[32,32]",
    "--set",
    "ddpg_critic_hidden=[32,32]",
    "--set",
    "warmup_steps=50",
    "--set",
    "replay_capacity=20000",
];

fn train(dir: &Path, algo: &str, encoding: &str, episodes: &str, extra: &[&str]) -> String {
    let mut args = vec![
        "train",
        "--algo",
        algo,
        "--encoding",
        encoding,
        "--scenario",
        "tiny",
        "--episodes",
        episodes,
        "--steps-per-episode",
        "200",
        "--checkpoint-every",
        "1",
        "--quiet",
        "--device",
        "cpu",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    ok(agdrp(&args))
}

/// `agdrp train --resume DIR --episodes TOTAL` on CPU; it must succeed.
fn resume(dir: &Path, total: &str) {
    ok(agdrp(&[
        "train",
        "--resume",
        dir.to_str().unwrap(),
        "--episodes",
        total,
        "--quiet",
        "--device",
        "cpu",
    ]));
}

/// A run directory's `config.json`.
fn config_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap()
}

fn metrics_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1
}

#[test]
fn sac_and_ddpg_train_write_metrics_checkpoints_and_a_policy_that_evaluates() {
    for algo in ["sac", "ddpg"] {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        // DDPG under the paper's argmax next-hop decoding, SAC under the default (residual);
        // the policy file carries which.
        let extra: &[&str] = if algo == "ddpg" {
            &["--route-decoding", "argmax"]
        } else {
            &[]
        };
        train(&dir, algo, "per-vehicle", "2", extra);
        assert_eq!(metrics_rows(&dir), 2);
        let header = std::fs::read(dir.join("policy.safetensors")).unwrap();
        let header = String::from_utf8_lossy(&header[..header.len().min(8192)]);
        let want = if algo == "ddpg" { "argmax" } else { "residual" };
        assert!(
            header.contains(want),
            "{algo}: route decoding {want} not in the file"
        );
        for f in [
            "config.json",
            "policy.safetensors",
            "checkpoint/agent.safetensors",
            "checkpoint/replay.bin",
            "checkpoint/trainer.json",
            "policies/ep-000002.safetensors",
        ] {
            assert!(dir.join(f).exists(), "{algo}: {f}");
        }
        let policy = dir.join("policy.safetensors");
        let out = ok(agdrp(&[
            "evaluate",
            "--policy",
            policy.to_str().unwrap(),
            "--scenario",
            "tiny",
            "--seeds",
            "1..3",
            "--json",
        ]));
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        for key in common::JSON_CONTRACT_KEYS {
            assert!(v.get(key).is_some(), "{algo}: {key} missing");
        }
        assert_eq!(v["per_seed"].as_array().unwrap().len(), 3);
        assert!(v["note"].is_null(), "evaluated on its own scenario");
        // The same policy drives `simulate` too, and acts on another scenario with a note.
        let out = ok(agdrp(&[
            "simulate",
            "--policy",
            policy.to_str().unwrap(),
            "--scenario",
            "paper",
            "--json",
        ]));
        let s: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(s["vehicles"], 40);
    }
}

#[test]
fn resuming_continues_exactly_as_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    train(&a, "sac", "per-vehicle", "3", &[]);
    train(&b, "sac", "per-vehicle", "2", &[]);
    resume(&b, "3");
    assert_eq!(metrics_rows(&b), 3);
    let pa = std::fs::read(a.join("policy.safetensors")).unwrap();
    let pb = std::fs::read(b.join("policy.safetensors")).unwrap();
    assert!(
        pa == pb,
        "resumed policy differs from the uninterrupted one"
    );
    let col = |d: &PathBuf| -> Vec<String> {
        std::fs::read_to_string(d.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(10).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(col(&a), col(&b));
}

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

#[test]
fn sigint_saves_a_checkpoint_that_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let mut args: Vec<&str> = vec![
        "train",
        "--algo",
        "ddpg",
        "--scenario",
        "tiny",
        "--episodes",
        "1000",
        "--steps-per-episode",
        "100",
        "--checkpoint-every",
        "1000",
        "--quiet",
        "--device",
        "cpu",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(&SMALL);
    let child = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !dir.join("metrics.csv").exists() || metrics_rows(&dir) < 2 {
        assert!(
            std::time::Instant::now() < deadline,
            "training produced no episodes"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("--resume"), "{stderr}");
    let done = metrics_rows(&dir);
    assert!(dir.join("checkpoint/trainer.json").exists());
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("checkpoint/trainer.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        state["episode"].as_u64().unwrap() as usize,
        done,
        "checkpoint at the last finished episode"
    );
    let total = (done + 1).to_string();
    resume(&dir, &total);
    assert_eq!(metrics_rows(&dir), done + 1);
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
fn mask_idle_directions_is_saved_with_the_run_and_refused_for_the_central_encoding() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("masked");
    train(&dir, "sac", "per-vehicle", "1", &["--mask-idle-directions"]);
    let cfg = config_json(&dir);
    assert_eq!(
        cfg["agent"]["action_mask"],
        serde_json::json!({ "flag_feature": 1, "components": [0, 1, 2, 3] })
    );
    let out = tmp.path().join("central");
    let e = err(agdrp(&[
        "train",
        "--encoding",
        "central",
        "--scenario",
        "tiny",
        "--mask-idle-directions",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(
        e.contains("--mask-idle-directions") && e.contains("per-vehicle"),
        "{e}"
    );
    assert!(!out.join("config.json").exists(), "nothing written");
}

#[test]
fn route_prior_weight_is_saved_with_the_run_and_refused_where_zero_routes_nowhere() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("pulled");
    train(
        &dir,
        "ddpg",
        "per-vehicle",
        "1",
        &["--route-prior-weight", "0.5"],
    );
    let cfg = config_json(&dir);
    assert_eq!(
        cfg["agent"]["action_prior"],
        serde_json::json!({ "components": [0, 1, 2, 3], "weight": 0.5 })
    );
    let refused =
        |extra: &[&str], want: &[&str]| train_refused(&tmp.path().join("refused"), extra, want);
    refused(
        &["--encoding", "central", "--route-prior-weight", "1"],
        &["--route-prior-weight", "per-vehicle"],
    );
    refused(
        &["--route-decoding", "argmax", "--route-prior-weight", "1"],
        &["--route-prior-weight", "residual"],
    );
    refused(&["--route-prior-weight=-1"], &["-1", ">= 0"]);
}

#[test]
fn a_residual_aoi_aware_policy_keeps_its_penalty_in_its_file_and_a_bad_one_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("aoi-base");
    train(
        &dir,
        "ddpg",
        "per-vehicle",
        "1",
        &[
            "--route-decoding",
            "residual-aoi-aware:8",
            "--route-prior-weight",
            "0.5",
        ],
    );
    let cfg = config_json(&dir);
    assert_eq!(
        cfg["route_decoding"],
        serde_json::json!({ "residual-aoi-aware": 8.0 })
    );
    let policy = dir.join("policy.safetensors");
    let out = ok(agdrp(&[
        "evaluate",
        "--policy",
        policy.to_str().unwrap(),
        "--scenario",
        "tiny",
        "--seeds",
        "1..2",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["per_seed"].as_array().map(Vec::len), Some(2), "{v}");
    for (spec, says) in [
        ("residual-aoi-aware", "needs its penalty"),
        ("residual-aoi-aware:0", "> 0"),
        ("residual-aoi-aware:much", "not a number"),
    ] {
        let out = tmp.path().join("refused");
        let e = err(agdrp(&[
            "train",
            "--scenario",
            "tiny",
            "--quiet",
            "--route-decoding",
            spec,
            "--out",
            out.to_str().unwrap(),
        ]));
        assert!(
            e.contains(says) && e.contains("route-decoding"),
            "{spec}: {e}"
        );
        assert!(!out.exists(), "nothing written for {spec}");
    }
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

#[test]
fn a_route_critic_run_saves_both_rewards_resumes_exactly_and_is_refused_where_it_cannot_apply() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let extra = ["--objective", "agdrp", "--route-critic"];
    train(&a, "sac", "per-vehicle", "3", &extra);
    train(&b, "sac", "per-vehicle", "2", &extra);
    assert_eq!(
        config_json(&a)["agent"]["route_critic"],
        serde_json::json!({ "components": [0, 1, 2, 3] })
    );
    // The checkpoint's replay buffer is format version 2 with two rewards per transition.
    let replay = std::fs::read(b.join("checkpoint").join("replay.bin")).unwrap();
    assert_eq!(replay[8..12], 2u32.to_le_bytes());
    assert_eq!(replay[52..60], 2u64.to_le_bytes());
    resume(&b, "3");
    assert!(
        std::fs::read(a.join("policy.safetensors")).unwrap()
            == std::fs::read(b.join("policy.safetensors")).unwrap(),
        "the resumed route-critic run's policy differs from the uninterrupted one"
    );
    let refused =
        |extra: &[&str], want: &str| train_refused(&tmp.path().join("refused"), extra, &[want]);
    let flag = |extra: &'static [&'static str]| [&["--route-critic"][..], extra].concat();
    refused(
        &flag(&["--objective", "travel-time"]),
        "needs --objective agdrp",
    );
    refused(&flag(&["--algo", "ddpg"]), "--algo sac only");
    refused(
        &flag(&["--encoding", "central"]),
        "needs --encoding per-vehicle",
    );
    // Set through --set instead of the flag, it must fit the run all the same.
    refused(
        &[
            "--objective",
            "travel-time",
            "--set",
            "route_critic={components=[0,1,2,3]}",
        ],
        "route_critic needs",
    );
}

/// `DIR/selection.json` with each evaluation's `wall_s` left out (it is a timing).
fn selection(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("selection.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for e in v["evaluations"].as_array_mut().unwrap() {
        e.as_object_mut().unwrap().remove("wall_s");
    }
    v
}

/// The episodes `selection.json` evaluated, and its best.
fn evaluated(dir: &Path) -> (Vec<u64>, u64) {
    let v = selection(dir);
    let eps = v["evaluations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["episode"].as_u64().unwrap())
        .collect();
    (eps, v["best"]["episode"].as_u64().unwrap())
}

#[test]
fn select_seeds_evaluates_each_checkpoint_keeps_the_best_and_changes_no_training() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    let sel = [
        "--select-seeds",
        "900..901",
        "--select-metric",
        "travel-time",
    ];
    let out = train(&a, "sac", "per-vehicle", "3", &sel);
    train(&b, "sac", "per-vehicle", "3", &[]);
    // Training is bit-identical with and without the selection.
    for f in ["policy.safetensors", "policies/ep-000002.safetensors"] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs with the selection on"
        );
    }
    assert!(!b.join("selection.json").exists() && !b.join("best.safetensors").exists());
    let (eps, best) = evaluated(&a);
    assert_eq!(eps, vec![1, 2, 3]);
    let v = selection(&a);
    assert_eq!(v["seeds"], serde_json::json!([900, 901]));
    assert_eq!(v["metric"], "travel-time");
    let tts: Vec<f64> = v["evaluations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["mean_vehicle_travel_time_s"].as_f64().unwrap())
        .collect();
    let min = tts.iter().cloned().fold(f64::INFINITY, f64::min);
    assert_eq!(tts[best as usize - 1], min, "{tts:?}");
    assert!(
        std::fs::read(a.join("best.safetensors")).unwrap()
            == std::fs::read(a.join(format!("policies/ep-{best:06}.safetensors"))).unwrap()
    );
    assert!(out.contains("best checkpoint"), "{out}");
    assert_eq!(
        config_json(&a)["select"]["seeds"],
        serde_json::json!([900, 901])
    );
    // The best policy evaluates like any policy file, with the figures the selection saw.
    let best_tt = ok(agdrp(&[
        "evaluate",
        "--policy",
        a.join("best.safetensors").to_str().unwrap(),
        "--scenario",
        "tiny",
        "--seeds",
        "900..901",
        "--json",
    ]));
    let e: serde_json::Value = serde_json::from_str(&best_tt).unwrap();
    let got = e["mean_vehicle_travel_time_s"].as_f64().unwrap();
    assert!((got - min).abs() < 1e-9, "{got} vs {min}");

    // Resumed, the run selects as the uninterrupted one did.
    train(&c, "sac", "per-vehicle", "2", &sel);
    assert_eq!(evaluated(&c).0, vec![1, 2]);
    resume(&c, "3");
    assert_eq!(selection(&c), selection(&a));
    // A resumed run keeps the selection it started with.
    let e = err(agdrp(&[
        "train",
        "--resume",
        c.to_str().unwrap(),
        "--episodes",
        "4",
        "--select-seeds",
        "950",
    ]));
    assert!(e.contains("fixed at its start"), "{e}");
    assert_eq!(selection(&c), selection(&a));

    // A training seed (tiny trains on seed 1) is refused before anything is written.
    let d = tmp.path().join("d");
    let e = err(agdrp(&[
        "train",
        "--scenario",
        "tiny",
        "--episodes",
        "1",
        "--select-seeds",
        "0..3",
        "--out",
        d.to_str().unwrap(),
    ]));
    assert!(e.contains("selection seed 1 is a training seed"), "{e}");
    assert!(!d.exists());
}

#[test]
fn agdrp_select_evaluates_a_finished_run_reuses_its_evaluations_and_refuses_other_seeds() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    train(&dir, "ddpg", "per-vehicle", "2", &[]);
    let d = dir.to_str().unwrap();
    let select = |extra: &[&str]| {
        let mut args = vec!["select", "--run", d];
        args.extend_from_slice(extra);
        agdrp(&args)
    };
    let out = ok(select(&["--seeds", "900,902"]));
    assert!(out.contains("best: episode"), "{out}");
    let (eps, _) = evaluated(&dir);
    assert_eq!(eps, vec![1, 2]);
    let raw = || std::fs::read_to_string(dir.join("selection.json")).unwrap();
    let walls = |t: &str| -> Vec<f64> {
        let v: serde_json::Value = serde_json::from_str(t).unwrap();
        v["evaluations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["wall_s"].as_f64().unwrap())
            .collect()
    };
    let first = raw();
    // Another metric re-picks from the same evaluations (their timings show none re-ran).
    let json = ok(select(&[
        "--seeds",
        "900,902",
        "--metric",
        "travel-time",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["metric"], "travel-time");
    assert_eq!(walls(&raw()), walls(&first));
    // Other seeds, a training seed, and a directory that is no run are refused; the file
    // stays as it was.
    let before = raw();
    let e = err(select(&["--seeds", "903"]));
    assert!(e.contains("900,902") && e.contains("903"), "{e}");
    let e = err(select(&["--seeds", "1"]));
    assert!(e.contains("training seed"), "{e}");
    assert_eq!(raw(), before);
    // A checkpoint file that is not the episode its name says is refused by name.
    std::fs::copy(
        dir.join("policies/ep-000001.safetensors"),
        dir.join("policies/ep-000005.safetensors"),
    )
    .unwrap();
    let e = err(select(&["--seeds", "900,902"]));
    assert!(
        e.contains("ep-000005.safetensors") && e.contains("policy of episode 1, not 5"),
        "{e}"
    );
    assert_eq!(raw(), before);
    let e = err(agdrp(&[
        "select",
        "--run",
        tmp.path().to_str().unwrap(),
        "--seeds",
        "900",
    ]));
    assert!(e.contains("config.json"), "{e}");
}

#[test]
fn a_route_guard_is_saved_in_the_policy_file_can_be_overridden_and_is_refused_where_it_means_nothing(
) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("guarded");
    train(
        &dir,
        "ddpg",
        "per-vehicle",
        "1",
        &["--route-guard", "downhill"],
    );
    assert_eq!(config_json(&dir)["route_guard"], "downhill");
    let policy = dir.join("policy.safetensors");
    let file = agdrp::agent::policy_file::PolicyFile::load(&policy).expect("policy file");
    assert_eq!(
        file.meta.route_guard,
        agdrp::policy::decode::RouteGuard::Downhill
    );
    let eval = |extra: &[&str]| {
        let mut args = vec!["evaluate", "--policy", policy.to_str().unwrap()];
        args.extend_from_slice(&["--scenario", "tiny", "--seeds", "1", "--json"]);
        args.extend_from_slice(extra);
        serde_json::from_str::<serde_json::Value>(&ok(agdrp(&args))).unwrap()
    };
    assert_eq!(eval(&[])["note"], serde_json::Value::Null);
    let v = eval(&["--route-guard", "none"]);
    let note = v["note"].as_str().unwrap_or_default();
    assert!(
        note.contains("route guard none") && note.contains("the file's is downhill"),
        "{v}"
    );
    // Without the flag a run writes no guard, and its files read as before.
    let plain = tmp.path().join("plain");
    train(&plain, "ddpg", "per-vehicle", "1", &[]);
    assert!(config_json(&plain).get("route_guard").is_none());
    let refused = |args: &[&str], want: &[&str]| {
        let e = err(agdrp(args));
        for w in want {
            assert!(e.contains(w), "{w:?} in {e}");
        }
    };
    let out = tmp.path().join("refused");
    let guard_refused = |extra: &[&str], want: &[&str]| train_refused(&out, extra, want);
    guard_refused(
        &["--route-decoding", "argmax", "--route-guard", "downhill"],
        &["--route-guard downhill", "residual", "argmax"],
    );
    guard_refused(
        &["--encoding", "central", "--route-guard", "downhill"],
        &["--route-guard downhill", "per-vehicle"],
    );
    guard_refused(
        &["--route-guard", "uphill"],
        &["uphill", "none or downhill"],
    );
    refused(
        &[
            "evaluate",
            "--policy",
            "travel-time+round-robin",
            "--scenario",
            "tiny",
            "--seeds",
            "1",
            "--route-guard",
            "downhill",
        ],
        &["--route-guard downhill", "analytic"],
    );
    let argmax = tmp.path().join("argmax");
    train(
        &argmax,
        "ddpg",
        "per-vehicle",
        "1",
        &["--route-decoding", "argmax"],
    );
    let file = argmax.join("policy.safetensors");
    refused(
        &[
            "evaluate",
            "--policy",
            file.to_str().unwrap(),
            "--scenario",
            "tiny",
            "--seeds",
            "1",
            "--route-guard",
            "downhill",
        ],
        &["--route-guard downhill", "decodes its next hops by argmax"],
    );
}
