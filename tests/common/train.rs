//! The `agdrp` binary run as a child process, and small training runs on `tiny` (small
//! networks, CPU) for the tests of training, evaluation and policy files.

use std::path::Path;
use std::process::{Command, Output};

/// Runs the `agdrp` binary with `args`.
pub fn agdrp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(args)
        .output()
        .expect("run agdrp")
}

/// `o`'s stdout; it must have succeeded (else its stderr is shown).
pub fn ok(o: Output) -> String {
    assert!(
        o.status.success(),
        "stderr:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// `o`'s stderr; it must have failed (else its stdout is shown).
pub fn err(o: Output) -> String {
    assert!(
        !o.status.success(),
        "should fail; stdout:\n{}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `agdrp train --scenario tiny --quiet EXTRA… --out OUT` fails, its message holds every
/// `want`, and it leaves no run in `out`.
pub fn train_refused(out: &Path, extra: &[&str], want: &[&str]) {
    let mut args = vec!["train", "--scenario", "tiny", "--quiet"];
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    let e = err(agdrp(&args));
    for w in want {
        assert!(e.contains(w), "{w:?} in {e}");
    }
    assert!(!out.join("config.json").exists(), "nothing written");
}

/// `--set`s that make every network small and the replay short, so training runs in seconds.
pub const SMALL: [&str; 14] = [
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

/// `agdrp train --algo ALGO --encoding ENCODING --scenario tiny --episodes EPISODES` (200 steps
/// each, a checkpoint every episode, [`SMALL`] networks, on CPU) into `dir`, with `extra`; it
/// must succeed. Returns its stdout.
pub fn train(dir: &Path, algo: &str, encoding: &str, episodes: &str, extra: &[&str]) -> String {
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
pub fn resume(dir: &Path, total: &str) {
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
pub fn config_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap()
}

/// The episodes in a run directory's `metrics.csv` (its rows after the header).
pub fn metrics_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1
}
