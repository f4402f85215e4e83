//! The experiment's report phase: `DIR/summary.csv`, `DIR/summary.json` and `DIR/REPORT.md`,
//! and the reading of the table on stdout.
//!
//! `summary.json` is typed ([`Summary`], each row an [`Evaluation`] with its labels) and
//! printed through a `serde_json::Value`, whose sorted keys are the order it has always had.

use super::evaluate::Evaluations;
use super::train::Trained;
use super::{episodes, write_file, ExperimentArgs, Plan, BASELINE, FIGURES, ORACLE};
use crate::agent::evaluation::Evaluation;
use crate::report::{self, PolicyRow, ReportInfo};
use serde::Serialize;

/// One row of `summary.json`: the policy's `agdrp evaluate --json` object with the table's
/// labels and the command that repeats it.
#[derive(Clone, Debug, Serialize)]
pub(super) struct SummaryRow {
    #[serde(flatten)]
    pub evaluation: Evaluation,
    pub label: String,
    pub kind: &'static str,
    pub algo: Option<String>,
    pub objective: Option<String>,
    pub router: Option<String>,
    pub scheduler: Option<String>,
    pub command: String,
}

impl SummaryRow {
    /// `evaluation` labelled as `row` is, evaluated by `command`.
    pub fn new(evaluation: Evaluation, row: &PolicyRow, command: String) -> Self {
        SummaryRow {
            evaluation,
            label: row.policy.clone(),
            kind: row.kind.as_str(),
            algo: row.algo.clone(),
            objective: row.objective.clone(),
            router: row.router.clone(),
            scheduler: row.scheduler.clone(),
            command,
        }
    }
}

/// `DIR/summary.json`: what the experiment ran and every policy's evaluation.
#[derive(Serialize)]
struct Summary<'a> {
    scenario: &'a str,
    scenario_spec: &'a str,
    seeds: &'a [u64],
    training_seed: u64,
    vary_seed: bool,
    episodes: u64,
    steps_per_episode: u64,
    encoding: &'static str,
    device: &'a str,
    aoi_bound_slots: f64,
    slot_ms: f64,
    runs: Vec<RunEpisodes<'a>>,
    commands: Commands<'a>,
    wall_s: Walls,
    rows: Vec<&'a SummaryRow>,
}

#[derive(Serialize)]
struct RunEpisodes<'a> {
    name: &'a str,
    episodes: u64,
}

/// The commands that repeat the experiment, each training run and each evaluation.
#[derive(Serialize)]
struct Commands<'a> {
    experiment: &'a str,
    train: &'a [String],
    evaluate: Vec<&'a str>,
}

/// The phases' wall times in seconds.
#[derive(Serialize)]
struct Walls {
    train: f64,
    evaluate: f64,
}

/// Writes the summaries and the report (`notes` first, then the report's own notes) and
/// prints the reading of the table.
pub(super) fn write(
    plan: &Plan,
    args: &ExperimentArgs,
    trained: &Trained,
    evaluated: &Evaluations,
    mut notes: Vec<String>,
) -> anyhow::Result<()> {
    let results = &evaluated.results;
    let rows: Vec<PolicyRow> = results.iter().map(|e| e.row.clone()).collect();
    write_file(&plan.out, "summary.csv", &report::summary_csv(&rows))?;
    let summary = Summary {
        scenario: &plan.scenario.name,
        scenario_spec: &args.scenario,
        seeds: &plan.seeds,
        training_seed: args.seed,
        vary_seed: args.vary_seed,
        episodes: args.episodes,
        steps_per_episode: args.steps_per_episode,
        encoding: args.encoding.name(),
        device: &args.knobs.device,
        aoi_bound_slots: plan.scenario.aoi_bound_slots(),
        slot_ms: plan.scenario.slot_ms,
        runs: (trained.run_episodes.iter())
            .map(|(name, episodes)| RunEpisodes {
                name,
                episodes: *episodes,
            })
            .collect(),
        commands: Commands {
            experiment: &plan.command,
            train: &trained.commands,
            evaluate: results.iter().map(|e| e.summary.command.as_str()).collect(),
        },
        wall_s: Walls {
            train: trained.train_s,
            evaluate: evaluated.eval_s,
        },
        rows: results.iter().map(|e| &e.summary).collect(),
    };
    let summary = serde_json::to_value(&summary).expect("summary serialises");
    write_file(
        &plan.out,
        "summary.json",
        &serde_json::to_string_pretty(&summary).expect("summary serialises"),
    )?;

    notes.push(format!(
        "Runs (in `runs/`): {}.",
        trained
            .run_episodes
            .iter()
            .map(|(n, e)| format!("`{n}` {}", episodes(*e)))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    notes.push(
        "Fig. 3 plots each run's own training reward: the `travel-time` runs train with w′ = 0, \
         so their curves lack the AoI term and are not on the agdrp runs' scale; the table \
         scores every policy with the scenario's full reward."
            .to_string(),
    );
    notes.push(format!(
        "Figs. 4 and 5 show one traced episode on the first evaluation seed ({}); the \
         analytic baseline there is `{BASELINE}`, the dashed reference `{ORACLE}`. Per-slot \
         traces: `traces/`.",
        plan.seeds[0]
    ));
    let info = ReportInfo {
        title: format!("AGDRP experiment: scenario {}", plan.scenario.name),
        command: plan.command.clone(),
        scenario: plan.scenario.name.clone(),
        scenario_description: plan.scenario.description.clone(),
        training: format!(
            "DDPG and SAC × objectives `agdrp` and `travel-time`; {} × {} steps, {} \
             encoding, training seed {}",
            episodes(args.episodes),
            args.steps_per_episode,
            args.encoding.name(),
            if args.vary_seed {
                format!(
                    "{}..{} (a new fleet each episode)",
                    args.seed,
                    args.seed.saturating_add(args.episodes.saturating_sub(1))
                )
            } else {
                format!(
                    "{} (the same fleet every episode, as in the paper)",
                    args.seed
                )
            }
        ),
        seeds: plan.seeds.clone(),
        seeds_text: plan.seeds_str.clone(),
        slot_ms: plan.scenario.slot_ms,
        aoi_bound_slots: plan.scenario.aoi_bound_slots(),
        plots: FIGURES
            .iter()
            .map(|(f, title)| (title.to_string(), format!("plots/{f}")))
            .collect(),
        notes,
    };
    let report_path = write_file(
        &plan.out,
        "REPORT.md",
        &report::report_markdown(&info, &rows),
    )?;

    for line in report::reading(&rows) {
        println!("{}", line.replace("**", "").replace('`', ""));
    }
    println!(
        "wrote {} (training {:.1} s, evaluation {:.1} s, total {:.1} s)",
        report_path.display(),
        trained.train_s,
        evaluated.eval_s,
        plan.started.elapsed().as_secs_f64()
    );
    Ok(())
}
