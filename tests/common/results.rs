//! The helpers of the tests that re-derive docs/RESULTS.md's tables from the evaluation
//! outputs committed under docs/results/ (`scripts/paired.py` over them).

use std::path::Path;
use std::process::{Command, Output};

/// `python3 scripts/paired.py ARGS…` in the repository root.
pub fn paired(args: &[String]) -> Output {
    Command::new("python3")
        .arg("scripts/paired.py")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("python3 runs scripts/paired.py")
}

/// docs/RESULTS.md as committed.
pub fn results_md() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/RESULTS.md"))
        .expect("docs/RESULTS.md")
}

/// Each `(fig, text)`: `fig` is in `scripts/paired.py`'s output `out` and `text` in RESULTS.md.
pub fn figures_in_both(out: &str, results: &str, pairs: &[(&str, &str)]) {
    for (fig, text) in pairs {
        assert!(out.contains(fig), "{fig} in {out}");
        assert!(results.contains(text), "{text:?} in RESULTS.md");
    }
}

/// The `congested` gap-decomposition evaluations.
pub const G: &str = "docs/results/gap-decomposition";

/// The committed test-seed evaluation of `run`'s checkpoint `episode` (20 or 24).
pub fn test_eval(run: &str, episode: u64) -> String {
    let (p, r) = (
        "docs/results/congested-aoi-base",
        "docs/results/congested-route-critic",
    );
    match episode {
        20 => format!("{r}/checkpoints/{run}-ep20-eval-1001-1015.json"),
        24 if run.contains("-rc-") || run.ends_with("-s301") => {
            format!("{r}/{run}-eval-1001-1015.json")
        }
        24 => format!("{p}/{run}-eval-1001-1015.json"),
        e => panic!("{run}: no test evaluation of episode {e}"),
    }
}

/// The `congested` runs trained with checkpoint selection on.
pub const SEL: &str = "docs/results/congested-selection";
