//! docs/RESULTS.md's multi-run tables are `scripts/paired.py` over the evaluation outputs
//! committed under docs/results/: these tests re-derive one published row and one paired
//! difference from those files, so a changed file, script or number cannot go unnoticed.

use std::path::Path;
use std::process::{Command, Output};

const M: &str = "docs/results/congested-more-seeds";
const S: &str = "docs/results/congested/summary.json";

fn paired(args: &[String]) -> Output {
    Command::new("python3")
        .arg("scripts/paired.py")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("python3 runs scripts/paired.py")
}

fn shipped_and_oracle() -> Vec<String> {
    vec![
        format!("shipped={M}/shipped-1001-1003.json"),
        format!("shipped={M}/shipped-1004-1005.json"),
        format!("shipped={M}/shipped-1006-1015.json"),
        format!("oracle={S}:oracle+round-robin"),
        format!("oracle={M}/oracle+round-robin-1006-1015.json"),
        "--".into(),
        "shipped,oracle".into(),
    ]
}

#[test]
fn the_shipped_policys_congested_figures_in_results_are_reproduced_from_the_committed_files() {
    let o = paired(&shipped_and_oracle());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let row = "12.79 ± 1.40 | 378.31 ± 45.87 | 100.0 | 15 of 15 | -2.5840 ± 0.1615 |";
    assert!(out.contains(&format!("| `shipped` | {row}")), "{out}");
    assert!(
        out.contains("shipped − oracle: +33.83 ± 52.06 s (+9.8%), lower on 3 of 15"),
        "{out}"
    );
    let results =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/RESULTS.md"))
            .expect("docs/RESULTS.md");
    assert!(results.contains(row), "RESULTS.md no longer shows the row");
    assert!(
        results.contains("+33.8 ± 52.1 s"),
        "nor the paired difference"
    );
}

#[test]
fn two_files_that_disagree_on_a_seed_are_refused_by_name() {
    let o = paired(&[
        format!("x={M}/shipped-1006-1015.json"),
        format!("x={M}/sac-agdrp-1006-1015.json"),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("x: seed 1006 differs between files"), "{err}");
}
