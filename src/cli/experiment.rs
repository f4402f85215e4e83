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

use super::evaluate::{evaluate, load_policy, parse_seeds, Seeds};
use super::load_scenario;
use super::train::{apply_overrides, selection_line, Knobs};
use crate::agent::policy_file::scenario_sha256;
use crate::agent::run_dir::TrainEvent;
use crate::agent::torch::{build_agent, parse_device};
use crate::agent::train::{EncodingKind, EpisodeLog, Objective, TrainConfig, Trainer};
use crate::agent::{run_dir, select, AgentConfig, Algo};
use crate::policy::{ROUTERS, SCHEDULERS};
use crate::report::plots::{self, Interval, Reference, RoadSeries, Series};
use crate::report::{self, Estimate, PolicyKind, PolicyRow, ReportInfo};
use crate::sim::metrics::write_trace_csv;
use crate::sim::runner::mean_ci95;
use crate::sim::seeds::seeds_spec;
use crate::sim::{run_episode, Environment, Scenario, TraceRow};
use anyhow::{bail, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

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

/// Paths where two configs differ, ignoring `episodes` (numbers compared with a relative
/// tolerance, so a JSON round trip is not a difference).
fn config_diff(stored: &TrainConfig, fresh: &TrainConfig) -> Vec<String> {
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

/// The episode counter of the run's latest checkpoint, if it has one.
fn checkpoint_episode(dir: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(dir.join("checkpoint").join("trainer.json")).ok()?;
    serde_json::from_str::<Value>(&text).ok()?["episode"].as_u64()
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

/// `1 episode`, `3 episodes`.
fn episodes(n: u64) -> String {
    format!("{n} episode{}", if n == 1 { "" } else { "s" })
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
        match checkpoint_episode(dir) {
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
    drop(env);
    let agent = build_agent(&cfg.agent, obs_dim, act_dim, device)?;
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
    let outcome = run_dir::train(dir, &mut t, stop, device, |event| match event {
        TrainEvent::Episode(log) => {
            bar.set_message(log_line(log));
            bar.set_position(log.episode);
            last = Some(log.clone());
        }
        TrainEvent::Selected(e, best) => bar.set_message(selection_line(e, best)),
    })?;
    if outcome == run_dir::TrainOutcome::Interrupted {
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

/// One evaluated policy with its traced episode.
struct Evaluated {
    row: PolicyRow,
    json: Value,
    trace: Vec<TraceRow>,
    road_tt: Vec<Option<f64>>,
}

fn estimate(v: &Value, key: &str) -> Estimate {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    Estimate::new(f(key), f(&format!("{key}_ci95")))
}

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
    let mut v = evaluate(env, policy.as_mut(), seeds, note, None)
        .with_context(|| format!("evaluating {}", row.policy))?;
    env.set_trace(true);
    let traced = run_episode(env, policy.as_mut(), seeds[0]);
    let trace = env.trace().map(<[TraceRow]>::to_vec).unwrap_or_default();
    let road_tt = env.road_travel_times_s();
    env.set_trace(false);
    traced.with_context(|| format!("traced episode of {}", row.policy))?;

    let slot_ms = scenario.slot_ms;
    let arrival: Vec<f64> = v["per_seed"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|r| r["arrival_rate"].as_f64().unwrap_or(f64::NAN))
                .collect()
        })
        .unwrap_or_default();
    let (ar, ar_ci) = mean_ci95(&arrival);
    row.mean_aoi_slots = estimate(&v, "mean_aoi_slots");
    row.mean_aoi_ms = row.mean_aoi_slots.scaled(slot_ms);
    row.mean_road_travel_time_s = estimate(&v, "mean_road_travel_time_s");
    row.mean_vehicle_travel_time_s = estimate(&v, "mean_vehicle_travel_time_s");
    row.arrival_rate = Estimate::new(ar, ar_ci);
    row.mean_reward = estimate(&v, "mean_reward");
    if let Some(o) = v.as_object_mut() {
        o.insert("label".into(), json!(row.policy));
        o.insert("kind".into(), json!(row.kind.as_str()));
        for (k, x) in [
            ("algo", &row.algo),
            ("objective", &row.objective),
            ("router", &row.router),
            ("scheduler", &row.scheduler),
        ] {
            o.insert(k.into(), json!(x));
        }
        o.insert("command".into(), json!(command));
    }
    Ok(Evaluated {
        row,
        json: v,
        trace,
        road_tt,
    })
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

fn interrupted(msg: &str) -> ! {
    eprintln!("{msg}");
    std::process::exit(130)
}

pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let argv: Vec<String> = std::env::args().collect();
    let command = shell_join(&argv);
    let scenario = load_scenario(&args.scenario)?;
    let device = parse_device(&args.knobs.device)?;
    tch::set_num_threads(args.knobs.torch_threads);
    let seeds = args.eval_seeds.0.clone();
    let seeds_str = seeds_spec(&seeds);
    let out = args.out.clone();
    let configs: Vec<(String, Algo, Objective, TrainConfig)> = RUNS
        .iter()
        .map(|&(a, o)| Ok((run_name(a, o), a, o, train_config(&scenario, a, o, &args)?)))
        .collect::<anyhow::Result<_>>()?;
    let mut notes = Vec::new();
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

    // 1. Training.
    let quote = |p: &Path| shell_quote(&p.display().to_string());
    let mut train_commands = Vec::new();
    let mut run_episodes = Vec::new();
    for (name, algo, objective, cfg) in &configs {
        let dir = out.join("runs").join(name);
        let mut cmd = vec![
            "agdrp train".to_string(),
            format!("--algo {}", algo.as_str()),
            format!("--objective {}", objective.name()),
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
        if args.knobs.route_guard != crate::policy::decode::RouteGuard::None {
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
        if args.knobs.route_critic && cfg.agent.route_critic.is_some() {
            cmd.push("--route-critic".to_string());
        }
        cmd.extend(
            args.knobs
                .set
                .iter()
                .map(|s| format!("--set {}", shell_quote(s))),
        );
        if let Some(sel) = &cfg.select {
            cmd.push(format!(
                "--select-seeds {} --select-metric {}",
                seeds_spec(&sel.seeds),
                sel.metric.name()
            ));
        }
        cmd.push(format!("--device {}", shell_quote(&args.knobs.device)));
        cmd.push(format!("--torch-threads {}", args.knobs.torch_threads));
        cmd.push(format!("--out {}", quote(&dir)));
        train_commands.push(cmd.join(" "));

        let t0 = Instant::now();
        match train_run(&dir, name, cfg, device, &stop, args.quiet)? {
            RunOutcome::Complete { episodes } => {
                eprintln!("{name}: complete ({}), training skipped", self::episodes(episodes));
                run_episodes.push((name.clone(), episodes));
            }
            RunOutcome::Trained { from, to, last } => {
                let what = if from > 0 {
                    format!("resumed at episode {from}, trained to {to}")
                } else {
                    format!("trained {}", self::episodes(to))
                };
                eprintln!(
                    "{name}: {what} in {:.1} s{}",
                    t0.elapsed().as_secs_f64(),
                    last.map(|l| format!("; last episode {}", log_line(&l)))
                        .unwrap_or_default()
                );
                run_episodes.push((name.clone(), to));
            }
            RunOutcome::Interrupted { at } => interrupted(&format!(
                "interrupted: {name} checkpointed at episode {at} in {}; run the same command again to continue",
                dir.display()
            )),
        }
    }
    let train_s = started.elapsed().as_secs_f64();

    // 2–3. Evaluation and traced episodes.
    let eval_start = Instant::now();
    let mut env = Environment::new(scenario.clone()).context("building the environment")?;
    let mut specs: Vec<(String, PolicyRow)> = Vec::new();
    for (name, algo, objective, cfg) in &configs {
        let mut row = empty_row(name.clone(), PolicyKind::Learned);
        row.algo = Some(algo.as_str().into());
        row.objective = Some(objective.name().into());
        let dir = out.join("runs").join(name);
        let file = if cfg.select.is_some() {
            "best.safetensors"
        } else {
            "policy.safetensors"
        };
        specs.push((dir.join(file).display().to_string(), row));
    }
    if let Some(sel) = configs.iter().find_map(|c| c.3.select.as_ref()) {
        let picked: Vec<String> = configs
            .iter()
            .map(|(name, ..)| {
                let dir = out.join("runs").join(name);
                let best = select::read_selection(&dir)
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
        if stop.load(Ordering::SeqCst) {
            bar.abandon_with_message("interrupted");
            interrupted("interrupted during evaluation; training is saved: run the same command again to evaluate");
        }
        bar.set_message(row.policy.clone());
        let cmd = format!(
            "agdrp evaluate --policy {} --scenario {} --seeds {} --device {} --json",
            shell_quote(&spec),
            shell_quote(&args.scenario),
            seeds_str,
            shell_quote(&args.knobs.device)
        );
        results.push(evaluate_policy(
            &mut env,
            &scenario,
            &spec,
            row,
            &seeds,
            &args.knobs.device,
            cmd,
        )?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let eval_s = eval_start.elapsed().as_secs_f64();

    // 4. Tables, traces and figures.
    let rows: Vec<PolicyRow> = results.iter().map(|e| e.row.clone()).collect();
    let write = |name: &str, text: &str| -> anyhow::Result<PathBuf> {
        let p = out.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        Ok(p)
    };
    write("summary.csv", &report::summary_csv(&rows))?;
    let traces = out.join("traces");
    std::fs::create_dir_all(&traces).with_context(|| format!("creating {}", traces.display()))?;
    for e in &results {
        let p = traces.join(format!("{}.csv", e.row.policy));
        let f = std::fs::File::create(&p).with_context(|| format!("writing {}", p.display()))?;
        write_trace_csv(&e.trace, scenario.slot_ms, std::io::BufWriter::new(f))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    {
        let roads = results.iter().map(|e| e.road_tt.len()).max().unwrap_or(0);
        let mut csv = String::from("road");
        for e in &results {
            csv.push(',');
            csv.push_str(&e.row.policy);
        }
        csv.push('\n');
        for r in 0..roads {
            csv.push_str(&r.to_string());
            for e in &results {
                csv.push(',');
                if let Some(Some(x)) = e.road_tt.get(r) {
                    csv.push_str(&x.to_string());
                }
            }
            csv.push('\n');
        }
        write("traces/road_travel_times.csv", &csv)?;
    }

    let plots_dir = out.join("plots");
    let by_name = |n: &str| results.iter().find(|e| e.row.policy == n);
    let learned: Vec<&Evaluated> = results
        .iter()
        .filter(|e| e.row.kind == PolicyKind::Learned)
        .collect();
    let mut curves = Vec::new();
    for (name, _, objective, _) in &configs {
        let dir = out.join("runs").join(name);
        let mut by_ep = BTreeMap::new();
        match run_dir::read_metrics(&dir) {
            Ok(logs) => logs.into_iter().for_each(|l| {
                by_ep.insert(l.episode, l.mean_reward);
            }),
            Err(e) => eprintln!("warning: {name}: no training curve: {e}"),
        }
        curves.push(Series {
            label: if *objective == Objective::TravelTime {
                format!("{name} (w′ = 0)")
            } else {
                name.clone()
            },
            points: by_ep.into_iter().map(|(e, r)| (e as f64, r)).collect(),
            dashed: false,
        });
    }
    plots::reward_curves(&plots_dir.join(FIGURES[0].0), &curves)?;

    let slot_ms = scenario.slot_ms;
    let aoi_series = |e: &Evaluated| Series {
        label: e.row.policy.clone(),
        points: e
            .trace
            .iter()
            .map(|r| (r.time_s, r.mean_aoi_slots * slot_ms))
            .collect(),
        dashed: false,
    };
    let mut fig4: Vec<Series> = learned.iter().map(|e| aoi_series(e)).collect();
    fig4.extend(by_name(BASELINE).map(aoi_series));
    let bound_ms = scenario.aoi_bound_slots() * slot_ms;
    plots::aoi_over_time(&plots_dir.join(FIGURES[1].0), &fig4, Some(bound_ms))?;

    let road_series = |e: &Evaluated, dashed: bool| RoadSeries {
        label: e.row.policy.clone(),
        travel_time_s: e.road_tt.clone(),
        dashed,
    };
    let mut fig5: Vec<RoadSeries> = learned.iter().map(|e| road_series(e, false)).collect();
    fig5.extend(by_name(BASELINE).map(|e| road_series(e, false)));
    fig5.extend(by_name(ORACLE).map(|e| road_series(e, true)));
    plots::road_travel_times(&plots_dir.join(FIGURES[2].0), &fig5)?;

    let fig6: Vec<Interval> = rows
        .iter()
        .map(|r| Interval {
            label: r.policy.clone(),
            mean: r.mean_vehicle_travel_time_s.mean,
            ci95: r.mean_vehicle_travel_time_s.ci95,
        })
        .collect();
    let reference = by_name(ORACLE).map(|e| Reference {
        label: ORACLE.to_string(),
        value: e.row.mean_vehicle_travel_time_s.mean,
    });
    plots::vehicle_travel_times(&plots_dir.join(FIGURES[3].0), &fig6, reference.as_ref())?;
    // PNG copies are a convenience: a failure is a note in the report, never a lost run.
    let pngs = crate::report::png::Rasteriser::new(2.0).and_then(|r| {
        FIGURES
            .iter()
            .try_for_each(|(f, _)| r.convert(&plots_dir.join(f)).map(drop))
    });
    if let Err(e) = pngs {
        eprintln!("warning: {e}");
        notes.push(format!("No PNG copies of the figures: {e}."));
    }

    let eval_commands: Vec<&Value> = results.iter().map(|e| &e.json["command"]).collect();
    let summary = json!({
        "scenario": scenario.name,
        "scenario_spec": args.scenario,
        "seeds": seeds,
        "training_seed": args.seed,
        "vary_seed": args.vary_seed,
        "episodes": args.episodes,
        "steps_per_episode": args.steps_per_episode,
        "encoding": args.encoding.name(),
        "device": args.knobs.device,
        "aoi_bound_slots": scenario.aoi_bound_slots(),
        "slot_ms": slot_ms,
        "runs": run_episodes.iter().map(|(n, e)| json!({"name": n, "episodes": e})).collect::<Vec<_>>(),
        "commands": {
            "experiment": command,
            "train": train_commands,
            "evaluate": eval_commands,
        },
        "wall_s": {"train": train_s, "evaluate": eval_s},
        "rows": results.iter().map(|e| &e.json).collect::<Vec<_>>(),
    });
    write(
        "summary.json",
        &serde_json::to_string_pretty(&summary).expect("summary serialises"),
    )?;

    notes.push(format!(
        "Runs (in `runs/`): {}.",
        run_episodes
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
        seeds[0]
    ));
    let info = ReportInfo {
        title: format!("AGDRP experiment: scenario {}", scenario.name),
        command: command.clone(),
        scenario: scenario.name.clone(),
        scenario_description: scenario.description.clone(),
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
        seeds: seeds.clone(),
        seeds_text: seeds_str.clone(),
        slot_ms,
        aoi_bound_slots: scenario.aoi_bound_slots(),
        plots: FIGURES
            .iter()
            .map(|(f, title)| (title.to_string(), format!("plots/{f}")))
            .collect(),
        notes,
    };
    let report_path = write("REPORT.md", &report::report_markdown(&info, &rows))?;

    for line in report::reading(&rows) {
        println!("{}", line.replace("**", "").replace('`', ""));
    }
    println!(
        "wrote {} (training {:.1} s, evaluation {:.1} s, total {:.1} s)",
        report_path.display(),
        train_s,
        eval_s,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting_leaves_plain_words_and_quotes_the_rest() {
        assert_eq!(shell_quote("--set"), "--set");
        assert_eq!(shell_quote("warmup_steps=20"), "warmup_steps=20");
        assert_eq!(
            shell_quote("sac_actor_hidden=[16,16]"),
            "'sac_actor_hidden=[16,16]'"
        );
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn config_differences_name_the_fields_and_ignore_episodes() {
        let scenario = load_scenario("tiny").unwrap();
        let args = ExperimentArgs {
            scenario: "tiny".into(),
            out: PathBuf::from("x"),
            episodes: 3,
            steps_per_episode: 10,
            checkpoint_every: 10,
            encoding: EncodingKind::PerVehicle,
            eval_seeds: Seeds(vec![1]),
            seed: 1,
            vary_seed: false,
            knobs: Knobs {
                set: vec![],
                device: "cpu".into(),
                torch_threads: 1,
                progress_shaping: 1.0,
                idle_transitions: 4,
                aoi_credit: 1.0,
                progress_potential: crate::policy::potential::ProgressPotential::FreeFlow,
                rb_decoding: crate::policy::decode::RbDecoding::AoiWeighted,
                route_decoding: crate::policy::decode::RouteDecoding::Argmax,
                route_guard: crate::policy::decode::RouteGuard::None,
                mask_idle_directions: false,
                route_prior_weight: 0.0,
                route_critic: false,
                select_seeds: None,
                select_metric: crate::agent::select::SelectMetric::Return,
            },
            quiet: true,
        };
        let a = train_config(&scenario, Algo::Sac, Objective::Agdrp, &args).unwrap();
        let mut b = a.clone();
        b.episodes = 99;
        assert!(config_diff(&a, &b).is_empty());
        let roundtrip: TrainConfig =
            serde_json::from_str(&serde_json::to_string_pretty(&a).unwrap()).unwrap();
        assert!(config_diff(&roundtrip, &a).is_empty());
        b.agent.sac_actor_hidden = vec![8];
        b.steps_per_episode = 11;
        assert_eq!(
            config_diff(&a, &b),
            vec!["agent.sac_actor_hidden", "steps_per_episode"]
        );
    }

    #[test]
    fn the_experiment_refuses_to_override_the_algorithm_or_seed() {
        let scenario = load_scenario("tiny").unwrap();
        let mut args = ExperimentArgs {
            scenario: "tiny".into(),
            out: PathBuf::from("x"),
            episodes: 1,
            steps_per_episode: 1,
            checkpoint_every: 10,
            encoding: EncodingKind::PerVehicle,
            eval_seeds: Seeds(vec![1]),
            seed: 1,
            vary_seed: false,
            knobs: Knobs {
                set: vec!["algo=ddpg".into()],
                device: "cpu".into(),
                torch_threads: 1,
                progress_shaping: 1.0,
                idle_transitions: 4,
                aoi_credit: 1.0,
                progress_potential: crate::policy::potential::ProgressPotential::FreeFlow,
                rb_decoding: crate::policy::decode::RbDecoding::AoiWeighted,
                route_decoding: crate::policy::decode::RouteDecoding::Argmax,
                route_guard: crate::policy::decode::RouteGuard::None,
                mask_idle_directions: false,
                route_prior_weight: 0.0,
                route_critic: false,
                select_seeds: None,
                select_metric: crate::agent::select::SelectMetric::Return,
            },
            quiet: true,
        };
        let e = train_config(&scenario, Algo::Sac, Objective::Agdrp, &args).unwrap_err();
        assert!(e.to_string().contains("--set algo"), "{e}");
        args.knobs.set = vec!["gamma=0.5".into()];
        let c = train_config(&scenario, Algo::Ddpg, Objective::TravelTime, &args).unwrap();
        assert_eq!((c.agent.gamma, c.agent.algo), (0.5, Algo::Ddpg));
        // --route-critic goes to the SAC-AGDRP run only.
        args.knobs.route_critic = true;
        for (algo, objective, has) in [
            (Algo::Sac, Objective::Agdrp, true),
            (Algo::Sac, Objective::TravelTime, false),
            (Algo::Ddpg, Objective::Agdrp, false),
        ] {
            let c = train_config(&scenario, algo, objective, &args).unwrap();
            assert_eq!(c.agent.route_critic.is_some(), has, "{algo} {objective:?}");
        }
    }
}
