//! `agdrp experiment` end to end on `tiny` with small networks: training, evaluation, the
//! summary files, the report and the four figures, then a second run that resumes.

use std::path::Path;
use std::process::{Command, Output};

const POLICIES: [&str; 20] = [
    "sac-agdrp",
    "sac-travel-time",
    "ddpg-agdrp",
    "ddpg-travel-time",
    "shortest-free-flow+round-robin",
    "shortest-free-flow+max-age-first",
    "shortest-free-flow+random",
    "shortest-free-flow+aoi-guaranteed",
    "travel-time+round-robin",
    "travel-time+max-age-first",
    "travel-time+random",
    "travel-time+aoi-guaranteed",
    "aoi-aware+round-robin",
    "aoi-aware+max-age-first",
    "aoi-aware+random",
    "aoi-aware+aoi-guaranteed",
    "oracle+round-robin",
    "oracle+max-age-first",
    "oracle+random",
    "oracle+aoi-guaranteed",
];

fn experiment(out: &Path, episodes: &str) -> Output {
    experiment_with(out, episodes, &[])
}

/// [`experiment`] with `extra` arguments.
fn experiment_with(out: &Path, episodes: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .arg("experiment")
        .args(extra)
        .args([
            "--scenario",
            "tiny",
            "--episodes",
            episodes,
            "--steps-per-episode",
            "60",
            "--eval-seeds",
            "1..2",
            "--device",
            "cpu",
            "--quiet",
            "--set",
            "sac_actor_hidden=[16,16]",
            "--set",
            "sac_critic_hidden=[16,16]",
            "--set",
            "sac_value_hidden=[16]",
            "--set",
            "ddpg_actor_hidden=[16,16]",
            "--set",
            "ddpg_critic_hidden=[16,16]",
            "--set",
            "warmup_steps=20",
            "--set",
            "replay_capacity=5000",
            "--out",
        ])
        .arg(out)
        .output()
        .expect("run agdrp")
}

fn ok(o: &Output) -> (String, String) {
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        o.status.code()
    );
    (stdout, stderr)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn assert_svg(p: &Path, titles: &[&str]) {
    let s = read(p);
    let t = s.trim_start();
    let t = if t.starts_with("<?xml") {
        &t[t.find("?>").expect("XML header ends") + 2..]
    } else {
        t
    };
    assert!(
        t.trim_start().starts_with("<svg"),
        "{} is not an SVG",
        p.display()
    );
    for title in titles {
        assert!(s.contains(title), "{} lacks {title:?}", p.display());
    }
}

#[test]
fn an_experiment_trains_evaluates_reports_and_plots_then_resumes_on_a_second_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let (stdout, stderr) = ok(&experiment(&out, "1"));
    assert!(stderr.contains("sac-agdrp: trained 1 episode "), "{stderr}");
    assert!(stdout.contains("REPORT.md"), "{stdout}");

    let summary: serde_json::Value =
        serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    let rows = summary["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), POLICIES.len());
    assert_eq!(summary["seeds"], serde_json::json!([1, 2]));
    assert_eq!(summary["commands"]["train"].as_array().unwrap().len(), 4);
    for (row, name) in rows.iter().zip(POLICIES) {
        assert_eq!(row["label"], name);
        assert_eq!(row["per_seed"].as_array().unwrap().len(), 2);
    }

    let csv = read(&out.join("summary.csv"));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), POLICIES.len() + 1, "{csv}");
    assert!(lines[0].starts_with("policy,kind,"));
    for (line, name) in lines[1..].iter().zip(POLICIES) {
        assert!(line.starts_with(&format!("{name},")), "{line}");
    }

    let report = read(&out.join("REPORT.md"));
    assert!(
        report.contains("| policy | kind | reward / step"),
        "{report}"
    );
    assert!(report.contains("--eval-seeds 1..2"));
    assert!(report.contains("AoI bound"));
    for name in POLICIES {
        assert!(report.contains(&format!("| `{name}` |")), "{name} missing");
    }
    for fig in [
        "fig3_reward.svg",
        "fig4_aoi.svg",
        "fig5_road_tt.svg",
        "fig6_vehicle_tt.svg",
    ] {
        assert!(
            report.contains(&format!("(plots/{fig})")),
            "{fig} not linked"
        );
    }
    assert!(report.contains("best learned"));

    let plots = out.join("plots");
    // PNG copies beside the SVGs (`make test` installs the font they need).
    for fig in ["fig3_reward", "fig4_aoi", "fig5_road_tt", "fig6_vehicle_tt"] {
        let png = std::fs::read(plots.join(format!("{fig}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{fig}.png");
        assert!(png.len() > 10_000, "{fig}.png is {} bytes", png.len());
    }
    assert_svg(
        &plots.join("fig3_reward.svg"),
        &["Training episode", "Mean reward per step", "sac-agdrp"],
    );
    assert_svg(
        &plots.join("fig4_aoi.svg"),
        &["Time (s)", "Mean AoI of active CVs (ms)", "AoI bound"],
    );
    assert_svg(
        &plots.join("fig5_road_tt.svg"),
        &[
            "Road index",
            "Mean realised road travel time (s)",
            "oracle+round-robin",
        ],
    );
    assert_svg(
        &plots.join("fig6_vehicle_tt.svg"),
        &["Policy", "Mean vehicle travel time (s)", "oracle+random"],
    );

    // A second run finds the four runs complete, skips training, and reports again.
    let metrics = read(&out.join("runs/sac-agdrp/metrics.csv"));
    let (_, stderr) = ok(&experiment(&out, "1"));
    for run in [
        "sac-agdrp",
        "sac-travel-time",
        "ddpg-agdrp",
        "ddpg-travel-time",
    ] {
        assert!(
            stderr.contains(&format!("{run}: complete (1 episode), training skipped")),
            "{stderr}"
        );
    }
    assert_eq!(read(&out.join("runs/sac-agdrp/metrics.csv")), metrics);
    let again: serde_json::Value = serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    assert_eq!(again["rows"].as_array().unwrap().len(), POLICIES.len());

    // More episodes: every run resumes from its checkpoint and continues.
    let (_, stderr) = ok(&experiment(&out, "2"));
    assert!(
        stderr.contains("sac-agdrp: resumed at episode 1, trained to 2"),
        "{stderr}"
    );
    let metrics = read(&out.join("runs/ddpg-travel-time/metrics.csv"));
    assert_eq!(metrics.lines().count(), 3, "{metrics}");
}

#[test]
fn an_experiment_refuses_a_run_directory_trained_with_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    ok(&experiment(&out, "1"));
    let o = Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args([
            "experiment",
            "--scenario",
            "tiny",
            "--episodes",
            "1",
            "--steps-per-episode",
            "30",
            "--eval-seeds",
            "1",
            "--device",
            "cpu",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("another configuration") && e.contains("steps_per_episode"),
        "{e}"
    );
}

#[test]
fn an_experiment_with_select_seeds_reports_each_runs_best_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let o = experiment_with(&out, "2", &["--select-seeds", "2,900"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("seed 2 is also an evaluation seed"), "{e}");
    assert!(
        !out.exists(),
        "a refused experiment wrote {}",
        out.display()
    );

    ok(&experiment_with(
        &out,
        "2",
        &["--select-seeds", "900", "--checkpoint-every", "1"],
    ));
    let summary: serde_json::Value =
        serde_json::from_str(&read(&out.join("summary.json"))).unwrap();
    for (i, run) in [
        "sac-agdrp",
        "sac-travel-time",
        "ddpg-agdrp",
        "ddpg-travel-time",
    ]
    .iter()
    .enumerate()
    {
        let d = out.join("runs").join(run);
        let sel: serde_json::Value =
            serde_json::from_str(&read(&d.join("selection.json"))).unwrap();
        // A checkpoint per episode: both are candidates.
        assert_eq!(sel["evaluations"].as_array().unwrap().len(), 2, "{run}");
        let best = sel["best"]["episode"].as_u64().unwrap();
        assert!(
            std::fs::read(d.join("best.safetensors")).unwrap()
                == std::fs::read(d.join(format!("policies/ep-{best:06}.safetensors"))).unwrap(),
            "{run}"
        );
        let train = summary["commands"]["train"][i].as_str().unwrap();
        assert!(
            train.contains("--checkpoint-every 1 ")
                && train.contains("--select-seeds 900 --select-metric return"),
            "{train}"
        );
        let eval = summary["commands"]["evaluate"][i].as_str().unwrap();
        assert!(eval.contains(&format!("{run}/best.safetensors")), "{eval}");
    }
    let report = read(&out.join("REPORT.md"));
    assert!(
        report.contains("best checkpoint by return on the selection seeds 900"),
        "{report}"
    );
}
