//! Training options through the `agdrp` binary, on `tiny` with small networks so it runs in
//! seconds on CPU: `--mask-idle-directions`, `--route-prior-weight`, the residual on the
//! `aoi-aware` router, `--route-critic` and `--route-guard` are saved with the run (and in its
//! policy file where they act at decision time) and refused where they cannot apply.

mod common;

use common::train::{agdrp, config_json, err, ok, resume, train, train_refused};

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
