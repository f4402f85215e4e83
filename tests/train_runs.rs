//! Training runs end to end through the `agdrp` binary, on `tiny` with small networks so it
//! runs in seconds on CPU: what a run writes (metrics, checkpoints, a policy that evaluates),
//! resuming exactly as an uninterrupted run, SIGINT saving a checkpoint that resumes, and
//! picking the best checkpoint on held-out seeds (`--select-seeds` and `agdrp select`).

mod common;

use common::train::{agdrp, config_json, err, metrics_rows, ok, resume, train, SMALL};
use std::path::{Path, PathBuf};
use std::process::Command;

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
