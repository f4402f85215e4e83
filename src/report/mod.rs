//! Experiment reports: the summary table (CSV and Markdown), a reading of it computed from the
//! numbers, and the paper's figures as SVG ([`plots`]). Pure: plain data in, text or files
//! out; no tch, no simulator.

pub mod plots;
pub mod png;

use serde::Serialize;
use std::fmt::Write as _;

/// A mean over seeds with its 95% confidence half-width (either may be NaN: unknown).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: f64,
}

impl Estimate {
    pub fn new(mean: f64, ci95: f64) -> Self {
        Estimate { mean, ci95 }
    }

    /// `mean ± ci` with `prec` decimals, `mean` alone without a CI, `n/a` without a mean.
    pub fn display(&self, prec: usize) -> String {
        match (self.mean.is_finite(), self.ci95.is_finite()) {
            (false, _) => "n/a".into(),
            (true, false) => format!("{:.prec$}", self.mean),
            (true, true) => format!("{:.prec$} ± {:.prec$}", self.mean, self.ci95),
        }
    }

    /// Both scaled by `k` (a unit change).
    pub fn scaled(&self, k: f64) -> Self {
        Estimate::new(self.mean * k, self.ci95 * k)
    }
}

/// Whether a policy was trained or is an analytic router + scheduler.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyKind {
    Learned,
    Analytic,
}

impl PolicyKind {
    pub fn as_str(self) -> &'static str {
        match self {
            PolicyKind::Learned => "learned",
            PolicyKind::Analytic => "analytic",
        }
    }
}

/// One evaluated policy: the row of `summary.csv` and of the report's table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PolicyRow {
    /// `sac-agdrp`, … for learned policies; `router+scheduler` for analytic ones.
    pub policy: String,
    pub kind: PolicyKind,
    /// Learned only.
    pub algo: Option<String>,
    pub objective: Option<String>,
    /// Analytic only.
    pub router: Option<String>,
    pub scheduler: Option<String>,
    pub mean_aoi_slots: Estimate,
    pub mean_aoi_ms: Estimate,
    pub mean_road_travel_time_s: Estimate,
    pub mean_vehicle_travel_time_s: Estimate,
    pub arrival_rate: Estimate,
    pub mean_reward: Estimate,
}

/// The router that sees the true link state (a reference, not deployable).
pub const ORACLE_ROUTER: &str = "oracle";

impl PolicyRow {
    /// An analytic policy a real BS could run (not the oracle reference).
    pub fn is_deployable_analytic(&self) -> bool {
        self.kind == PolicyKind::Analytic && self.router.as_deref() != Some(ORACLE_ROUTER)
    }

    fn metrics(&self) -> [Estimate; 6] {
        [
            self.mean_aoi_slots,
            self.mean_aoi_ms,
            self.mean_road_travel_time_s,
            self.mean_vehicle_travel_time_s,
            self.arrival_rate,
            self.mean_reward,
        ]
    }
}

/// The header of `summary.csv`.
pub const CSV_HEADER: &str = "policy,kind,algo,objective,router,scheduler,\
mean_aoi_slots,mean_aoi_slots_ci95,mean_aoi_ms,mean_aoi_ms_ci95,\
mean_road_travel_time_s,mean_road_travel_time_s_ci95,\
mean_vehicle_travel_time_s,mean_vehicle_travel_time_s_ci95,\
arrival_rate,arrival_rate_ci95,mean_reward,mean_reward_ci95";

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv_num(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

/// `summary.csv`: the header and one row per policy; unknown values are empty fields.
pub fn summary_csv(rows: &[PolicyRow]) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in rows {
        let opt = |o: &Option<String>| csv_field(o.as_deref().unwrap_or(""));
        let mut f = vec![
            csv_field(&r.policy),
            r.kind.as_str().to_string(),
            opt(&r.algo),
            opt(&r.objective),
            opt(&r.router),
            opt(&r.scheduler),
        ];
        for e in r.metrics() {
            f.push(csv_num(e.mean));
            f.push(csv_num(e.ci95));
        }
        out.push_str(&f.join(","));
        out.push('\n');
    }
    out
}

/// What the report says about the run besides the table.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportInfo {
    pub title: String,
    /// The exact command line.
    pub command: String,
    pub scenario: String,
    pub scenario_description: String,
    /// One line on training (episodes, steps, encoding, seed).
    pub training: String,
    pub seeds: Vec<u64>,
    pub seeds_text: String,
    pub slot_ms: f64,
    pub aoi_bound_slots: f64,
    /// `(caption, relative path)` of each figure.
    pub plots: Vec<(String, String)>,
    /// Extra notes (e.g. seed overlap), one bullet each.
    pub notes: Vec<String>,
}

fn kind_cell(r: &PolicyRow) -> String {
    match r.kind {
        PolicyKind::Learned => format!(
            "learned ({}, {})",
            r.algo.as_deref().unwrap_or("?"),
            r.objective.as_deref().unwrap_or("?")
        ),
        PolicyKind::Analytic if !r.is_deployable_analytic() => {
            "analytic (reference: true link state)".into()
        }
        PolicyKind::Analytic => "analytic".into(),
    }
}

/// `REPORT.md`.
pub fn report_markdown(info: &ReportInfo, rows: &[PolicyRow]) -> String {
    let mut s = String::new();
    let n = info.seeds.len();
    let _ = writeln!(s, "# {}\n", info.title);
    let _ = writeln!(s, "```sh\n{}\n```\n", info.command);
    let _ = writeln!(
        s,
        "- **Scenario:** `{}`{}",
        info.scenario,
        if info.scenario_description.is_empty() {
            String::new()
        } else {
            format!(" — {}", info.scenario_description)
        }
    );
    let _ = writeln!(s, "- **Training:** {}", info.training);
    let _ = writeln!(
        s,
        "- **Evaluation seeds:** {} ({n} seed{})",
        info.seeds_text,
        if n == 1 { "" } else { "s" }
    );
    let _ = writeln!(
        s,
        "- **AoI bound** (V/N − 1)/2: {:.3} slots = {:.2} ms (slot {} ms)",
        info.aoi_bound_slots,
        info.aoi_bound_slots * info.slot_ms,
        info.slot_ms
    );
    for note in &info.notes {
        let _ = writeln!(s, "- {note}");
    }
    let _ = writeln!(
        s,
        "\n## Results\n\nmean ± 95% CI (Student t) over the {n} evaluation seed{}; `n/a`: no value \
         (no CV arrived / no road traversed).\n",
        if n == 1 { "" } else { "s" }
    );
    let _ = writeln!(
        s,
        "| policy | kind | reward / step | AoI (slots) | AoI (ms) | road travel time (s) | vehicle travel time (s) | arrived (%) |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} | {} | {} | {} | {} |",
            r.policy,
            kind_cell(r),
            r.mean_reward.display(4),
            r.mean_aoi_slots.display(3),
            r.mean_aoi_ms.display(2),
            r.mean_road_travel_time_s.display(2),
            r.mean_vehicle_travel_time_s.display(2),
            r.arrival_rate.scaled(100.0).display(1),
        );
    }
    if !info.plots.is_empty() {
        let _ = writeln!(s, "\n## Figures\n");
        for (caption, path) in &info.plots {
            let _ = writeln!(s, "- [{caption}]({path})");
        }
        for (caption, path) in &info.plots {
            let _ = writeln!(s, "\n![{caption}]({path})");
        }
    }
    let _ = writeln!(s, "\n## Reading\n");
    let _ = writeln!(
        s,
        "Computed from the table above: the best learned policy against the best deployable \
         analytic policy (the oracle router, which reads the true link state, is excluded and \
         quoted as a reference).\n"
    );
    for line in reading(rows) {
        let _ = writeln!(s, "- {line}");
    }
    s
}

/// One metric the reading compares.
struct Criterion {
    name: &'static str,
    unit: &'static str,
    prec: usize,
    higher_is_better: bool,
    get: fn(&PolicyRow) -> Estimate,
}

const CRITERIA: [Criterion; 3] = [
    Criterion {
        name: "Reward per step",
        unit: "",
        prec: 4,
        higher_is_better: true,
        get: |r| r.mean_reward,
    },
    Criterion {
        name: "Vehicle travel time",
        unit: " s",
        prec: 2,
        higher_is_better: false,
        get: |r| r.mean_vehicle_travel_time_s,
    },
    Criterion {
        name: "Mean AoI",
        unit: " ms",
        prec: 2,
        higher_is_better: false,
        get: |r| r.mean_aoi_ms,
    },
];

fn best<'a>(rows: impl Iterator<Item = &'a PolicyRow>, c: &Criterion) -> Option<&'a PolicyRow> {
    rows.filter(|r| (c.get)(r).mean.is_finite()).reduce(|a, b| {
        let (x, y) = ((c.get)(a).mean, (c.get)(b).mean);
        let b_better = if c.higher_is_better { y > x } else { y < x };
        if b_better {
            b
        } else {
            a
        }
    })
}

/// The reading: for reward, vehicle travel time and AoI, the best learned policy vs the best
/// deployable analytic one, the gap, whether the 95% CIs overlap, and the oracle reference.
pub fn reading(rows: &[PolicyRow]) -> Vec<String> {
    let mut out = Vec::new();
    for c in &CRITERIA {
        let dir = if c.higher_is_better {
            "higher"
        } else {
            "lower"
        };
        let l = best(rows.iter().filter(|r| r.kind == PolicyKind::Learned), c);
        let a = best(rows.iter().filter(|r| r.is_deployable_analytic()), c);
        let val = |r: &PolicyRow| format!("{}{}", (c.get)(r).display(c.prec), c.unit);
        let mut line = format!("**{}** ({dir} is better): ", c.name);
        match (l, a) {
            (None, None) => line.push_str("no policy has a value."),
            (Some(l), None) => line.push_str(&format!(
                "best learned `{}` {}; no deployable analytic policy has a value.",
                l.policy,
                val(l)
            )),
            (None, Some(a)) => line.push_str(&format!(
                "no learned policy has a value; best deployable analytic `{}` {}.",
                a.policy,
                val(a)
            )),
            (Some(l), Some(a)) => {
                let (el, ea) = ((c.get)(l), (c.get)(a));
                line.push_str(&format!(
                    "best learned `{}` {}; best deployable analytic `{}` {}. ",
                    l.policy,
                    val(l),
                    a.policy,
                    val(a)
                ));
                let diff = el.mean - ea.mean;
                let learned_ahead = if c.higher_is_better {
                    diff > 0.0
                } else {
                    diff < 0.0
                };
                let rel = if ea.mean.abs() > 1e-12 {
                    format!(" ({:.1}%)", 100.0 * diff.abs() / ea.mean.abs())
                } else {
                    String::new()
                };
                if diff == 0.0 {
                    line.push_str("They are equal");
                } else {
                    line.push_str(&format!(
                        "The {} policy is ahead by {:.prec$}{}{rel}",
                        if learned_ahead { "learned" } else { "analytic" },
                        diff.abs(),
                        c.unit,
                        prec = c.prec
                    ));
                }
                if el.ci95.is_finite() && ea.ci95.is_finite() {
                    let overlap = diff.abs() <= el.ci95 + ea.ci95;
                    line.push_str(if overlap {
                        "; the 95% CIs overlap."
                    } else {
                        "; the 95% CIs do not overlap."
                    });
                } else {
                    line.push_str("; no CI (a single seed).");
                }
                let (ra, rb) = (l.arrival_rate.mean, a.arrival_rate.mean);
                if c.name == "Vehicle travel time" || (ra - rb).abs() > 0.005 {
                    line.push_str(&format!(
                        " Arrival rates: {:.1}% and {:.1}%{}.",
                        100.0 * ra,
                        100.0 * rb,
                        if c.name == "Vehicle travel time" {
                            " (travel time averages the CVs that arrived)"
                        } else {
                            ""
                        }
                    ));
                }
            }
        }
        let oracle = best(
            rows.iter()
                .filter(|r| r.kind == PolicyKind::Analytic && !r.is_deployable_analytic()),
            c,
        );
        if let Some(o) = oracle {
            line.push_str(&format!(" Reference `{}`: {}.", o.policy, val(o)));
        }
        out.push(line);
    }
    out
}

#[cfg(test)]
mod tests;
