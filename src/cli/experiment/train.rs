//! The experiment's training phase: the four runs' configs (built as `agdrp train` builds
//! them), and each run trained, resumed or — when its directory already holds the whole run —
//! skipped.

use super::{episodes, interrupted, shell_quote, ExperimentArgs, Plan, PlannedRun};
use crate::agent::policy_file::scenario_sha256;
use crate::agent::session::{self, TrainEvent, TrainOutcome};
use crate::agent::spec::{EpisodeLog, Objective, TrainConfig};
use crate::agent::torch::build_agent;
use crate::agent::train::Trainer;
use crate::agent::{run_dir, select, AgentConfig, Algo};
use crate::cli::train::{apply_overrides, selection_line};
use crate::policy::decode::RouteGuard;
use crate::sim::seeds::seeds_spec;
use crate::sim::{Environment, Scenario};
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The training config of one run, built exactly as `agdrp train` builds it.
pub fn train_config(
    scenario: &Scenario,
    algo: Algo,
    objective: Objective,
    args: &ExperimentArgs,
) -> anyhow::Result<TrainConfig> {
    for s in &args.knobs.set {
        let k = s.split_once('=').map_or(s.as_str(), |(k, _)| k).trim();
        if k == "algo" || k == "seed" {
            bail!("--set {k}: the experiment sets this itself (the algorithm per run; the seed with --seed)");
        }
    }
    let agent = AgentConfig {
        algo,
        seed: args.seed,
        ..AgentConfig::default()
    };
    let mut agent = args
        .knobs
        .apply_to_agent(apply_overrides(&agent, &args.knobs.set)?, args.encoding)?;
    if let Some(rc) = args
        .knobs
        .route_critic(algo, objective, args.encoding, false)?
    {
        agent.route_critic = Some(rc);
    }
    let (progress_shaping, idle_transitions_per_step) = args.knobs.per_vehicle()?;
    if objective == Objective::Agdrp && scenario.reward.w_aoi <= 0.0 {
        bail!(
            "the agdrp objective needs reward.w_aoi > 0 in scenario {}",
            scenario.name
        );
    }
    let mut cfg = TrainConfig {
        objective,
        encoding: args.encoding,
        episodes: args.episodes,
        steps_per_episode: args.steps_per_episode,
        checkpoint_every: args.checkpoint_every,
        vary_seed: args.vary_seed,
        scenario_sha256: scenario_sha256(scenario),
        scenario: scenario.clone(),
        agent,
        progress_shaping,
        idle_transitions_per_step,
        aoi_credit: args.knobs.aoi_credit,
        progress_potential: args.knobs.progress_potential,
        rb_decoding: args.knobs.rb_decoding,
        route_decoding: args.knobs.route_decoding,
        route_guard: args.knobs.route_guard(args.encoding)?,
        select: None,
    };
    cfg.select = args.knobs.select(&cfg)?;
    Ok(cfg)
}

/// Paths where two configs differ, ignoring `episodes` (numbers compared with a relative
/// tolerance, so a JSON round trip is not a difference).
pub(super) fn config_diff(stored: &TrainConfig, fresh: &TrainConfig) -> Vec<String> {
    fn walk(path: &str, a: &Value, b: &Value, out: &mut Vec<String>) {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(&p, u, v, out),
                        _ => out.push(p),
                    }
                }
            }
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
                for (i, (u, v)) in x.iter().zip(y).enumerate() {
                    walk(&format!("{path}[{i}]"), u, v, out);
                }
            }
            (Value::Number(x), Value::Number(y)) => {
                let (u, v) = (x.as_f64().unwrap_or(0.0), y.as_f64().unwrap_or(0.0));
                if (u - v).abs() > 1e-12 * u.abs().max(v.abs()).max(1.0) {
                    out.push(path.to_string());
                }
            }
            _ if a != b => out.push(path.to_string()),
            _ => {}
        }
    }
    let value = |c: &TrainConfig| {
        let mut v = serde_json::to_value(c).expect("config serialises");
        if let Some(o) = v.as_object_mut() {
            o.remove("episodes");
        }
        v
    };
    let mut out = Vec::new();
    walk("", &value(stored), &value(fresh), &mut out);
    // `path[i]` entries of one array collapse to the array.
    out.iter_mut().for_each(|p| {
        if let Some(i) = p.find('[') {
            p.truncate(i);
        }
    });
    out.dedup();
    out
}

/// How one training run went.
enum RunOutcome {
    Trained {
        from: u64,
        to: u64,
        last: Option<EpisodeLog>,
    },
    Complete {
        episodes: u64,
    },
    Interrupted {
        at: u64,
    },
}

fn log_line(l: &EpisodeLog) -> String {
    let tt = if l.mean_vehicle_travel_time_s.is_finite() {
        format!("{:.1} s", l.mean_vehicle_travel_time_s)
    } else {
        "n/a".into()
    };
    format!(
        "reward {:.4}/step  AoI {:.2} slots  TT {tt}  arrived {}",
        l.mean_reward, l.mean_aoi_slots, l.arrived
    )
}

fn train_run(
    dir: &Path,
    name: &str,
    cfg: &TrainConfig,
    device: tch::Device,
    stop: &AtomicBool,
    quiet: bool,
) -> anyhow::Result<RunOutcome> {
    let mut resume = false;
    if dir.join("config.json").exists() {
        let stored = run_dir::read_config(dir)?;
        let diff = config_diff(&stored, cfg);
        if !diff.is_empty() {
            bail!(
                "{} holds a run with another configuration (differs in: {}); use another --out or delete that run",
                dir.display(),
                diff.join(", ")
            );
        }
        match run_dir::checkpoint_episode(dir)? {
            Some(e)
                if e >= cfg.episodes
                    && dir.join("policy.safetensors").exists()
                    && (cfg.select.is_none() || select::has_evaluation(dir, e)) =>
            {
                return Ok(RunOutcome::Complete { episodes: e });
            }
            Some(_) => resume = true,
            None => {
                // Stopped before its first checkpoint: start over in place.
                let _ = std::fs::remove_file(dir.join("metrics.csv"));
            }
        }
    } else {
        run_dir::init(dir, cfg)?;
    }
    let env = Environment::new(cfg.effective_scenario())?;
    let (obs_dim, act_dim) = cfg.encoding.dims(&env);
    let agent_cfg = cfg.agent_for(env.network());
    drop(env);
    let agent = build_agent(&agent_cfg, obs_dim, act_dim, device)?;
    let mut t = Trainer::new(cfg.clone(), agent)?;
    if resume {
        run_dir::restore(dir, &mut t).with_context(|| format!("restoring {}", dir.display()))?;
    }
    let from = t.episode;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.episodes)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>16} {bar:28} {pos}/{len} ep  {msg}  [{elapsed_precise}, ETA {eta}]",
        )
        .expect("template"),
    );
    bar.set_prefix(name.to_string());
    bar.set_position(from);
    if resume {
        bar.set_message(format!("resumed at episode {from}"));
    }
    let mut last = None;
    let outcome = session::train(dir, &mut t, stop, device, |event| match event {
        TrainEvent::Episode(log) => {
            bar.set_message(log_line(log));
            bar.set_position(log.episode);
            last = Some(log.clone());
        }
        TrainEvent::Selected(e, best) => bar.set_message(selection_line(e, best)),
    })?;
    if outcome == TrainOutcome::Interrupted {
        bar.abandon_with_message("interrupted");
        return Ok(RunOutcome::Interrupted { at: t.episode });
    }
    if !dir.join("policy.safetensors").exists() {
        run_dir::save(dir, &t)?;
    }
    bar.finish();
    Ok(RunOutcome::Trained {
        from,
        to: t.episode,
        last,
    })
}

/// The `agdrp train` command that trains `run` into `dir` as the experiment does (for the
/// report: each run can be repeated alone).
fn train_command(args: &ExperimentArgs, run: &PlannedRun, dir: &Path) -> String {
    let mut cmd = vec![
        "agdrp train".to_string(),
        format!("--algo {}", run.algo.as_str()),
        format!("--objective {}", run.objective.name()),
        format!("--encoding {}", args.encoding.name()),
        format!("--scenario {}", shell_quote(&args.scenario)),
        format!("--episodes {}", args.episodes),
        format!("--steps-per-episode {}", args.steps_per_episode),
        format!("--seed {}", args.seed),
    ];
    if args.vary_seed {
        cmd.push("--vary-seed".to_string());
    }
    cmd.extend([
        format!("--checkpoint-every {}", args.checkpoint_every),
        format!("--progress-shaping {}", args.knobs.progress_shaping),
        format!(
            "--progress-potential {}",
            args.knobs.progress_potential.name()
        ),
        format!("--idle-transitions {}", args.knobs.idle_transitions),
        format!("--aoi-credit {}", args.knobs.aoi_credit),
        format!("--rb-decoding {}", args.knobs.rb_decoding.name()),
        format!("--route-decoding {}", args.knobs.route_decoding),
    ]);
    if args.knobs.route_guard != RouteGuard::None {
        cmd.push(format!("--route-guard {}", args.knobs.route_guard));
    }
    if args.knobs.mask_idle_directions {
        cmd.push("--mask-idle-directions".to_string());
    }
    if args.knobs.route_prior_weight > 0.0 {
        cmd.push(format!(
            "--route-prior-weight {}",
            args.knobs.route_prior_weight
        ));
    }
    // The flag's runs only (a `--set route_critic=…` is repeated below as it was given).
    if args.knobs.route_critic && run.cfg.agent.route_critic.is_some() {
        cmd.push("--route-critic".to_string());
    }
    cmd.extend(
        args.knobs
            .set
            .iter()
            .map(|s| format!("--set {}", shell_quote(s))),
    );
    if let Some(sel) = &run.cfg.select {
        cmd.push(format!(
            "--select-seeds {} --select-metric {}",
            seeds_spec(&sel.seeds),
            sel.metric.name()
        ));
    }
    cmd.push(format!("--device {}", shell_quote(&args.knobs.device)));
    cmd.push(format!("--torch-threads {}", args.knobs.torch_threads));
    cmd.push(format!("--out {}", shell_quote(&dir.display().to_string())));
    cmd.join(" ")
}

/// What the training phase hands on: the commands that repeat each run, the episodes each
/// run holds, and how long the phase took.
pub(super) struct Trained {
    pub commands: Vec<String>,
    /// (run name, episodes trained).
    pub run_episodes: Vec<(String, u64)>,
    pub train_s: f64,
}

/// Trains (or resumes, or skips when complete) each planned run in `DIR/runs/NAME`; a Ctrl-C
/// ends the process once the run in progress is checkpointed.
pub(super) fn train_all(plan: &Plan, args: &ExperimentArgs) -> anyhow::Result<Trained> {
    let mut trained = Trained {
        commands: Vec::new(),
        run_episodes: Vec::new(),
        train_s: 0.0,
    };
    for run in &plan.runs {
        let (name, dir) = (&run.name, plan.run_dir(&run.name));
        trained.commands.push(train_command(args, run, &dir));

        let t0 = Instant::now();
        match train_run(&dir, name, &run.cfg, plan.device, &plan.stop, args.quiet)? {
        RunOutcome::Complete { episodes } => {
            eprintln!("{name}: complete ({}), training skipped", super::episodes(episodes));
            trained.run_episodes.push((name.clone(), episodes));
        }
        RunOutcome::Trained { from, to, last } => {
            let what = if from > 0 {
                format!("resumed at episode {from}, trained to {to}")
            } else {
                format!("trained {}", episodes(to))
            };
            eprintln!(
                "{name}: {what} in {:.1} s{}",
                t0.elapsed().as_secs_f64(),
                last.map(|l| format!("; last episode {}", log_line(&l)))
                    .unwrap_or_default()
            );
            trained.run_episodes.push((name.clone(), to));
        }
        RunOutcome::Interrupted { at } => interrupted(&format!(
            "interrupted: {name} checkpointed at episode {at} in {}; run the same command again to continue",
            dir.display()
        )),
    }
    }
    trained.train_s = plan.started.elapsed().as_secs_f64();
    Ok(trained)
}
