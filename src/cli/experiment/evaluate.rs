//! The experiment's evaluation phase: the four learned policies and every router × scheduler
//! pair on the same held-out seeds, each with one traced episode on the first seed for
//! Figs. 4 and 5.

use super::report::SummaryRow;
use super::{interrupted, shell_quote, ExperimentArgs, Plan};
use crate::agent::evaluation::Evaluation;
use crate::agent::select;
use crate::cli::evaluate::{evaluate, load_policy};
use crate::policy::{ROUTERS, SCHEDULERS};
use crate::report::{Estimate, PolicyKind, PolicyRow};
use crate::sim::seeds::seeds_spec;
use crate::sim::{run_episode, Environment, Scenario, TraceRow};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::Ordering;
use std::time::Instant;

/// One evaluated policy with its traced episode: its table row, its `summary.json` row, and
/// what the figures draw.
pub(super) struct Evaluated {
    pub row: PolicyRow,
    pub summary: SummaryRow,
    pub trace: Vec<TraceRow>,
    pub road_tt: Vec<Option<f64>>,
}

/// Every policy evaluated, in table order, and the phase's wall time.
pub(super) struct Evaluations {
    pub results: Vec<Evaluated>,
    pub eval_s: f64,
}

/// Evaluates the learned policies (each run's best checkpoint with selection, else its last
/// policy; which one is a note in `notes`) and then every analytic pair. A Ctrl-C ends the
/// process between two policies.
pub(super) fn evaluate_all(
    plan: &Plan,
    args: &ExperimentArgs,
    notes: &mut Vec<String>,
) -> anyhow::Result<Evaluations> {
    let eval_start = Instant::now();
    let scenario = &plan.scenario;
    let mut env = Environment::new(scenario.clone()).context("building the environment")?;
    let mut specs: Vec<(String, PolicyRow)> = Vec::new();
    for run in &plan.runs {
        let mut row = empty_row(run.name.clone(), PolicyKind::Learned);
        row.algo = Some(run.algo.as_str().into());
        row.objective = Some(run.objective.name().into());
        let file = if run.cfg.select.is_some() {
            "best.safetensors"
        } else {
            "policy.safetensors"
        };
        specs.push((
            plan.run_dir(&run.name).join(file).display().to_string(),
            row,
        ));
    }
    if let Some(sel) = plan.runs.iter().find_map(|r| r.cfg.select.as_ref()) {
        let picked: Vec<String> = plan
            .runs
            .iter()
            .map(|r| {
                let name = &r.name;
                let best = select::read_selection(&plan.run_dir(name))
                    .ok()
                    .flatten()
                    .and_then(|s| s.best);
                match best {
                    Some(b) => format!("`{name}` episode {}", b.episode),
                    None => format!("`{name}` none"),
                }
            })
            .collect();
        notes.push(format!(
            "Learned policies: each run's best checkpoint by {} on the selection seeds {} \
             (`runs/*/selection.json`), not its last: {}.",
            sel.metric.name(),
            seeds_spec(&sel.seeds),
            picked.join(", ")
        ));
    }
    for r in ROUTERS {
        for s in SCHEDULERS {
            let name = format!("{r}+{s}");
            let mut row = empty_row(name.clone(), PolicyKind::Analytic);
            row.router = Some(r.into());
            row.scheduler = Some(s.into());
            specs.push((name, row));
        }
    }
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(specs.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{prefix:>16} {bar:28} {pos}/{len} policies  {msg}")
            .expect("template"),
    );
    bar.set_prefix("evaluate");
    let mut results = Vec::new();
    for (spec, row) in specs {
        if plan.stop.load(Ordering::SeqCst) {
            bar.abandon_with_message("interrupted");
            interrupted("interrupted during evaluation; training is saved: run the same command again to evaluate");
        }
        bar.set_message(row.policy.clone());
        let cmd = format!(
            "agdrp evaluate --policy {} --scenario {} --seeds {} --device {} --json",
            shell_quote(&spec),
            shell_quote(&args.scenario),
            plan.seeds_str,
            shell_quote(&args.knobs.device)
        );
        results.push(evaluate_policy(
            &mut env,
            scenario,
            &spec,
            row,
            &plan.seeds,
            &args.knobs.device,
            cmd,
        )?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(Evaluations {
        results,
        eval_s: eval_start.elapsed().as_secs_f64(),
    })
}

/// Evaluates `spec` as `agdrp evaluate` would (`command`, for the report), fills `row` from
/// the summary, and runs the traced episode on the first seed.
fn evaluate_policy(
    env: &mut Environment,
    scenario: &Scenario,
    spec: &str,
    mut row: PolicyRow,
    seeds: &[u64],
    device: &str,
    command: String,
) -> anyhow::Result<Evaluated> {
    let (mut policy, note) = load_policy(spec, scenario, env, device, None)?;
    if let Some(n) = &note {
        eprintln!("note: {}: {n}", row.policy);
    }
    let e = evaluate(env, policy.as_mut(), seeds, note, None)
        .with_context(|| format!("evaluating {}", row.policy))?;
    env.set_trace(true);
    let traced = run_episode(env, policy.as_mut(), seeds[0]);
    let trace = env.trace().map(<[TraceRow]>::to_vec).unwrap_or_default();
    let road_tt = env.road_travel_times_s();
    env.set_trace(false);
    traced.with_context(|| format!("traced episode of {}", row.policy))?;
    fill_row(&mut row, &e, scenario.slot_ms);
    let summary = SummaryRow::new(e, &row, command);
    Ok(Evaluated {
        row,
        summary,
        trace,
        road_tt,
    })
}

/// The table's figures of one policy from its evaluation (the arrival rate's CI over the
/// seeds, which the summary does not keep, from its per-seed runs).
fn fill_row(row: &mut PolicyRow, e: &Evaluation, slot_ms: f64) {
    let (ar, ar_ci) = e.ci95_of(|r| r.metrics.arrival_rate);
    row.mean_aoi_slots = Estimate::new(e.mean_aoi_slots, e.mean_aoi_slots_ci95);
    row.mean_aoi_ms = row.mean_aoi_slots.scaled(slot_ms);
    row.mean_road_travel_time_s =
        Estimate::new(e.mean_road_travel_time_s, e.mean_road_travel_time_s_ci95);
    row.mean_vehicle_travel_time_s = Estimate::new(
        e.mean_vehicle_travel_time_s,
        e.mean_vehicle_travel_time_s_ci95,
    );
    row.arrival_rate = Estimate::new(ar, ar_ci);
    row.mean_reward = Estimate::new(e.mean_reward, e.mean_reward_ci95);
}

fn empty_row(policy: String, kind: PolicyKind) -> PolicyRow {
    let nan = Estimate::new(f64::NAN, f64::NAN);
    PolicyRow {
        policy,
        kind,
        algo: None,
        objective: None,
        router: None,
        scheduler: None,
        mean_aoi_slots: nan,
        mean_aoi_ms: nan,
        mean_road_travel_time_s: nan,
        mean_vehicle_travel_time_s: nan,
        arrival_rate: nan,
        mean_reward: nan,
    }
}
