//! `agdrp experiment`: the paper's §IV end to end on one scenario.
//!
//! 1. trains DDPG and SAC, each with the AGDRP objective and the travel-time-only baseline,
//!    into `DIR/runs/{algo}-{objective}/` (a run directory that exists is resumed from its
//!    checkpoint, or skipped when complete, so an interrupted experiment continues);
//! 2. evaluates the four learned policies and all router × scheduler pairs on the same
//!    held-out seeds;
//! 3. runs one traced episode per policy on the first evaluation seed;
//! 4. writes `DIR/summary.csv`, `DIR/summary.json`, `DIR/REPORT.md`, the traces in
//!    `DIR/traces/`, and Figs. 3–6 as SVG in `DIR/plots/`.
//!
//! Ctrl-C saves a checkpoint of the run in progress and exits with status 130; the same command
//! continues where it stopped.
//!
//! This file holds the arguments, the plan every phase shares and [`run`]; the phases are
//! [`train`], [`evaluate`], [`figures`] and [`report`], in that order.

mod evaluate;
mod figures;
mod report;
#[cfg(test)]
mod tests;
mod train;

use super::evaluate::{parse_seeds, Seeds};
use super::load_scenario;
use super::train::Knobs;
use crate::agent::spec::{EncodingKind, Objective, TrainConfig};
use crate::agent::torch::parse_device;
use crate::agent::Algo;
use crate::sim::seeds::seeds_spec;
use crate::sim::Scenario;
use anyhow::{bail, Context};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

pub use train::train_config;

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Scenario file or built-in name.
    #[arg(long)]
    pub scenario: String,
    /// Output directory (created; an existing one is resumed).
    #[arg(long)]
    pub out: PathBuf,
    /// Training episodes per run (Table I: 1000).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Steps per training episode (Table I: 1000; a time-limit cut, not terminal).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps_per_episode: u64,
    /// Checkpoint every K training episodes (and at the end): the candidates of
    /// `--select-seeds`.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Observation encoding of the learned policies.
    #[arg(long, value_enum, default_value = "per-vehicle")]
    pub encoding: EncodingKind,
    /// Evaluation seeds, `A..B` (inclusive) or a comma list; held out from the training seed.
    #[arg(long, default_value = "1001..1020", value_parser = parse_seeds)]
    pub eval_seeds: Seeds,
    /// Training seed (fleet draw of every training episode, network init, exploration).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A new fleet draw per training episode (seed + episode) instead of the paper's one fixed
    /// fleet: what lets a policy generalise to the held-out evaluation seeds.
    #[arg(long)]
    pub vary_seed: bool,
    /// The training knobs of `agdrp train` (`--set` applies to all four runs; `--device` to
    /// training and the learned policies).
    #[command(flatten)]
    pub knobs: Knobs,
    /// No progress bars (one line per training run instead).
    #[arg(long)]
    pub quiet: bool,
}

/// The four training runs, in report order.
pub const RUNS: [(Algo, Objective); 4] = [
    (Algo::Sac, Objective::Agdrp),
    (Algo::Sac, Objective::TravelTime),
    (Algo::Ddpg, Objective::Agdrp),
    (Algo::Ddpg, Objective::TravelTime),
];

/// The figures in `DIR/plots/` (file, title), each as SVG and (with a system font) PNG.
pub const FIGURES: [(&str, &str); 4] = [
    ("fig3_reward.svg", "Fig. 3: training reward"),
    ("fig4_aoi.svg", "Fig. 4: mean AoI over time"),
    ("fig5_road_tt.svg", "Fig. 5: travel time per road"),
    ("fig6_vehicle_tt.svg", "Fig. 6: vehicle travel time"),
];
/// The analytic baseline drawn in Figs. 4 and 5.
pub const BASELINE: &str = "travel-time+round-robin";
/// The reference drawn dashed in Figs. 5 and 6.
pub const ORACLE: &str = "oracle+round-robin";

/// `sac-agdrp`, `ddpg-travel-time`, …: the run directory and policy name.
pub fn run_name(algo: Algo, objective: Objective) -> String {
    format!("{}-{}", algo.as_str(), objective.name())
}

/// One of the [`RUNS`] with its name and the config it trains with.
struct PlannedRun {
    name: String,
    algo: Algo,
    objective: Objective,
    cfg: TrainConfig,
}

/// What every phase reads: the experiment as checked before anything runs, so that a bad
/// flag fails before the first training episode.
struct Plan {
    started: Instant,
    /// The command line, shell-quoted (for the report).
    command: String,
    scenario: Scenario,
    device: tch::Device,
    seeds: Vec<u64>,
    /// `seeds` as `A..B` or a comma list.
    seeds_str: String,
    out: PathBuf,
    runs: Vec<PlannedRun>,
    /// Raised by Ctrl-C.
    stop: Arc<AtomicBool>,
}

impl Plan {
    /// Builds the four configs, checks the seeds (a training seed among the evaluation seeds
    /// is a note in `notes`), creates `DIR/runs/` and installs the Ctrl-C handler.
    fn new(args: &ExperimentArgs, notes: &mut Vec<String>) -> anyhow::Result<Plan> {
        let started = Instant::now();
        let argv: Vec<String> = std::env::args().collect();
        let command = shell_join(&argv);
        let scenario = load_scenario(&args.scenario)?;
        let device = parse_device(&args.knobs.device)?;
        tch::set_num_threads(args.knobs.torch_threads);
        let seeds = args.eval_seeds.0.clone();
        let seeds_str = seeds_spec(&seeds);
        let out = args.out.clone();
        let runs: Vec<PlannedRun> = RUNS
            .iter()
            .map(|&(algo, objective)| {
                Ok(PlannedRun {
                    name: run_name(algo, objective),
                    algo,
                    objective,
                    cfg: train_config(&scenario, algo, objective, args)?,
                })
            })
            .collect::<anyhow::Result<_>>()?;
        let training_seeds = if args.vary_seed {
            args.seed..args.seed.saturating_add(args.episodes)
        } else {
            args.seed..args.seed.saturating_add(1)
        };
        if let Some(s) = seeds.iter().find(|s| training_seeds.contains(s)) {
            let n = format!(
                "The evaluation seeds include the training seed {s}: that evaluation episode is not held out."
            );
            eprintln!("warning: {n}");
            notes.push(n);
        }
        if let Some(sel) = &args.knobs.select_seeds {
            if let Some(s) = sel.0.iter().find(|s| seeds.contains(s)) {
                bail!("--select-seeds {sel}: seed {s} is also an evaluation seed (--eval-seeds {seeds_str}); the selection must not see the evaluation's fleets");
            }
        }
        std::fs::create_dir_all(out.join("runs"))
            .with_context(|| format!("creating {}", out.display()))?;
        let stop = Arc::new(AtomicBool::new(false));
        {
            let stop = stop.clone();
            ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
                .context("installing the Ctrl-C handler")?;
        }
        Ok(Plan {
            started,
            command,
            scenario,
            device,
            seeds,
            seeds_str,
            out,
            runs,
            stop,
        })
    }

    /// `DIR/runs/NAME`.
    fn run_dir(&self, name: &str) -> PathBuf {
        self.out.join("runs").join(name)
    }
}

/// Trains the four runs, evaluates every policy, draws the figures and writes the report.
pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    let mut notes = Vec::new();
    let plan = Plan::new(&args, &mut notes)?;
    let trained = train::train_all(&plan, &args)?;
    let evaluated = evaluate::evaluate_all(&plan, &args, &mut notes)?;
    figures::write_all(&plan, &evaluated.results, &mut notes)?;
    report::write(&plan, &args, &trained, &evaluated, notes)
}

/// Writes `DIR/NAME` (the error names the file); returns its path.
fn write_file(out: &Path, name: &str, text: &str) -> anyhow::Result<PathBuf> {
    let p = out.join(name);
    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// Quotes `s` for a POSIX shell when it needs it.
pub fn shell_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./:=,+@%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn shell_join<S: AsRef<str>>(args: impl IntoIterator<Item = S>) -> String {
    args.into_iter()
        .map(|a| shell_quote(a.as_ref()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `1 episode`, `3 episodes`.
fn episodes(n: u64) -> String {
    format!("{n} episode{}", if n == 1 { "" } else { "s" })
}

/// Ends the process with status 130 after `msg` (what a Ctrl-C between phases does: the
/// training saved so far is kept, and the same command continues).
fn interrupted(msg: &str) -> ! {
    eprintln!("{msg}");
    std::process::exit(130)
}
