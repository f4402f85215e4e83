//! `agdrp train`: train DDPG or SAC on a scenario, with checkpoints and exact resume.

use super::load_scenario;
use crate::agent::config::{ActionMask, ActionPrior, RouteCritic};
use crate::agent::policy_file::scenario_sha256;
use crate::agent::select::CheckpointEval;
use crate::agent::session::{self, TrainEvent, TrainOutcome};
use crate::agent::spec::{EncodingKind, Objective, SelectConfig, SelectMetric, TrainConfig};
use crate::agent::torch::{build_agent, parse_device};
use crate::agent::train::Trainer;
use crate::agent::{run_dir, AgentConfig, Algo};
use crate::policy::decode::RbDecoding;
use crate::policy::decode::RouteDecoding;
use crate::policy::decode::RouteGuard;
use crate::policy::potential::ProgressPotential;
use crate::sim::{parse_seeds, Seeds};
use anyhow::{bail, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Algorithm.
    #[arg(long, default_value = "sac")]
    pub algo: Algo,
    /// AGDRP (w′ > 0, the scenario's reward) or the travel-time-only baseline (w′ = 0).
    #[arg(long, value_enum, default_value = "agdrp")]
    pub objective: Objective,
    /// Observation encoding.
    #[arg(long, value_enum, default_value = "per-vehicle")]
    pub encoding: EncodingKind,
    /// Scenario file or built-in name.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Total episodes (with --resume: the new total).
    #[arg(long)]
    pub episodes: Option<u64>,
    /// Steps per episode (Table I: 1000; a time-limit cut, not terminal).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps_per_episode: u64,
    /// Seed of the run (fleet draw, network init, exploration).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Draw a new fleet every episode (seed + episode) instead of the paper's one fixed seed.
    #[arg(long)]
    pub vary_seed: bool,
    /// Checkpoint every K episodes (and at the end).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub checkpoint_every: u64,
    /// Agent hyperparameters from a TOML file (keys of AgentConfig; see docs/TRAINING.md).
    #[arg(long, value_name = "FILE.toml")]
    pub agent_config: Option<PathBuf>,
    #[command(flatten)]
    pub knobs: Knobs,
    /// Run directory (created).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in DIR exactly where its last checkpoint left it.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// No progress bar (one line per episode instead).
    #[arg(long)]
    pub quiet: bool,
}

/// Training knobs shared by `train` and `experiment`.
#[derive(Clone, Debug, Args)]
pub struct Knobs {
    /// Override one hyperparameter, e.g. `--set gamma=0.95 --set sac_actor_hidden=[256,256]`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Compute device.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// libtorch CPU threads. Mini-batches of 32 gain nothing from more than one, and extra
    /// OpenMP threads spin against other work on a small machine.
    #[arg(long, default_value_t = 1, env = "AGDRP_TORCH_THREADS", value_parser = clap::value_parser!(i32).range(1..=256))]
    pub torch_threads: i32,
    /// Per-vehicle: weight of the progress term in each CV's reward (docs/TRAINING.md; 30 is
    /// the published experiment's, with the residual decoding; docs/RESULTS.md).
    #[arg(long, default_value_t = 30.0)]
    pub progress_shaping: f64,
    /// Per-vehicle: the remaining-time estimate Φ behind the progress term: `free-flow` or
    /// `estimated` (on the BS's T̂; docs/TRAINING.md).
    #[arg(long, default_value = "free-flow")]
    pub progress_potential: ProgressPotential,
    /// Per-vehicle: transitions kept per slot from CVs not deciding a next hop (0 = all).
    #[arg(long, default_value_t = 4)]
    pub idle_transitions: usize,
    /// Per-vehicle, `agdrp` objective: weight of each CV's own AoI in its reward, which
    /// credits RB priorities to the CV they concern (docs/TRAINING.md; 0 = team reward only).
    #[arg(long, default_value_t = 1.0)]
    pub aoi_credit: f64,
    /// Per-vehicle: how the RB output ranks CVs: `aoi-weighted` ((AoI + 1)·e^o, max-age-first
    /// at o = 0) or the paper's raw `priority` (docs/TRAINING.md).
    #[arg(long, default_value = "aoi-weighted")]
    pub rb_decoding: RbDecoding,
    /// Per-vehicle: how the direction outputs pick a next hop: `residual` (a learned e^{±1}
    /// correction to Dijkstra on T̂; measured against the paper's `argmax` in
    /// docs/RESULTS.md), `residual-aoi-aware:LAMBDA` (the same correction to the `aoi-aware`
    /// router at penalty LAMBDA) or `argmax`.
    #[arg(long, default_value = "residual")]
    pub route_decoding: RouteDecoding,
    /// Per-vehicle: train the direction outputs only on transitions of CVs deciding a next hop
    /// (the agent's `action_mask`; docs/TRAINING.md). Off: every transition, the paper's way.
    #[arg(long)]
    pub mask_idle_directions: bool,
    /// Per-vehicle, a residual route decoding: weight of the actor's pull of the direction
    /// outputs toward 0, i.e. toward the decoding's base router (Dijkstra on T̂ or
    /// `aoi-aware`; the agent's `action_prior`; docs/TRAINING.md). 0: no pull, the paper's way.
    #[arg(long, default_value_t = 0.0)]
    pub route_prior_weight: f64,
    /// Per-vehicle SAC, `agdrp` objective: train the direction outputs through a second
    /// critic pair that learns the reward without its AoI terms, the RB output through the
    /// full-reward pair (a critic per head; the agent's `route_critic`; docs/TRAINING.md).
    /// `experiment` gives it to its SAC-AGDRP runs only. Off: one critic pair, the paper's way.
    #[arg(long)]
    pub route_critic: bool,
    /// Evaluate each checkpoint's policy on these held-out seeds (`A..B` or `a,b,c`; none
    /// may be a training seed) and keep the best as `DIR/best.safetensors`, its figures in
    /// `DIR/selection.json` (SB3's EvalCallback; docs/TRAINING.md). `experiment` then reports
    /// its learned policies' best checkpoints. Off: the last checkpoint is the policy.
    #[arg(long, value_name = "SEEDS", value_parser = parse_seeds)]
    pub select_seeds: Option<Seeds>,
    /// What the selection keeps: the highest mean `return` under the run's objective, or the
    /// lowest mean vehicle `travel-time` (either way, a higher arrival rate first).
    #[arg(long, value_enum, default_value = "return")]
    pub select_metric: SelectMetric,
    /// Per-vehicle, a residual route decoding: `downhill` admits only next hops nearer the
    /// destination under the decoding's base costs, so while those hold no CV can be sent
    /// round in circles; `none` every legal one (docs/TRAINING.md, "Route guard"). Saved in the policy file.
    #[arg(long, default_value = "none")]
    pub route_guard: RouteGuard,
}

impl Knobs {
    /// `agent` with `--mask-idle-directions` and `--route-prior-weight` applied. Both are
    /// errors for the central encoding, whose direction outputs belong to every CV at once; the
    /// prior also needs the residual decoding, the only one where 0 means an analytic route.
    pub fn apply_to_agent(
        &self,
        mut agent: AgentConfig,
        encoding: EncodingKind,
    ) -> anyhow::Result<AgentConfig> {
        if self.mask_idle_directions {
            if !encoding.is_per_cv() {
                bail!("--mask-idle-directions needs --encoding per-vehicle or per-link");
            }
            agent.action_mask = Some(ActionMask::per_vehicle_directions());
        }
        let w = self.route_prior_weight;
        if !(w.is_finite() && w >= 0.0) {
            bail!("--route-prior-weight {w}: must be finite and >= 0");
        }
        if w > 0.0 {
            self.needs_residual(
                "--route-prior-weight",
                encoding,
                "a direction output of 0 is no router's choice",
            )?;
            agent.action_prior = Some(ActionPrior::per_vehicle_directions(w));
        }
        Ok(agent)
    }

    /// The agent's `route_critic` for an `algo`/`objective` run under `--route-critic` (`None`
    /// without it). It exists for SAC under the `agdrp` objective only — the travel-time reward
    /// has no AoI terms to leave out — so `train` refuses other runs (`refuse_elsewhere`) and
    /// `experiment` leaves them without it.
    pub fn route_critic(
        &self,
        algo: Algo,
        objective: Objective,
        encoding: EncodingKind,
        refuse_elsewhere: bool,
    ) -> anyhow::Result<Option<RouteCritic>> {
        if !self.route_critic {
            return Ok(None);
        }
        if !encoding.is_per_cv() {
            bail!("--route-critic needs --encoding per-vehicle or per-link");
        }
        if refuse_elsewhere {
            if algo != Algo::Sac {
                bail!("--route-critic is implemented for --algo sac only");
            }
            if objective != Objective::Agdrp {
                bail!("--route-critic needs --objective agdrp (the travel-time reward has no AoI terms to leave out)");
            }
        }
        Ok((algo == Algo::Sac && objective == Objective::Agdrp)
            .then(RouteCritic::per_vehicle_directions))
    }

    /// The checkpoint selection of `run` under `--select-seeds` (`None` without it), checked
    /// against the run's training seeds.
    pub fn select(&self, run: &TrainConfig) -> anyhow::Result<Option<SelectConfig>> {
        let Some(seeds) = &self.select_seeds else {
            return Ok(None);
        };
        let sel = SelectConfig {
            seeds: seeds.0.clone(),
            metric: self.select_metric,
        };
        sel.validate(run)
            .map_err(|e| anyhow::anyhow!("--select-seeds {seeds}: {e}"))?;
        Ok(Some(sel))
    }

    /// Refuses `flag` unless the run is per-vehicle with a residual `--route-decoding`; `why`
    /// says what the flag would miss under the run's decoding.
    fn needs_residual(&self, flag: &str, encoding: EncodingKind, why: &str) -> anyhow::Result<()> {
        if !encoding.is_per_cv() {
            bail!("{flag} needs --encoding per-vehicle or per-link");
        }
        if !self.route_decoding.is_residual() {
            bail!(
                "{flag} needs a residual --route-decoding (under {} {why})",
                self.route_decoding
            );
        }
        Ok(())
    }

    /// `--route-guard`, refused where it would mean nothing (the central encoding, `argmax`).
    pub fn route_guard(&self, encoding: EncodingKind) -> anyhow::Result<RouteGuard> {
        let g = self.route_guard;
        if g != RouteGuard::None {
            self.needs_residual(
                &format!("--route-guard {g}"),
                encoding,
                "the scores alone pick the hop",
            )?;
        }
        Ok(g)
    }

    /// `(progress_shaping, idle_transitions_per_step)` for a [`TrainConfig`], validated.
    pub fn per_vehicle(&self) -> anyhow::Result<(f64, Option<usize>)> {
        if !(self.progress_shaping.is_finite() && self.progress_shaping >= 0.0) {
            bail!(
                "--progress-shaping {}: must be finite and >= 0",
                self.progress_shaping
            );
        }
        if !(self.aoi_credit.is_finite() && self.aoi_credit >= 0.0) {
            bail!("--aoi-credit {}: must be finite and >= 0", self.aoi_credit);
        }
        Ok((
            self.progress_shaping,
            (self.idle_transitions > 0).then_some(self.idle_transitions),
        ))
    }
}

/// Applies `KEY=VALUE` overrides to an agent config through its serde form, so every field is
/// settable and an unknown key or a bad value is an error naming it.
pub fn apply_overrides(cfg: &AgentConfig, sets: &[String]) -> anyhow::Result<AgentConfig> {
    let mut v = serde_json::to_value(cfg)?;
    for s in sets {
        let Some((k, val)) = s.split_once('=') else {
            bail!("--set {s:?}: expected KEY=VALUE")
        };
        let parsed: serde_json::Value = toml::from_str::<toml::Table>(&format!("x = {val}"))
            .ok()
            .and_then(|t| t.get("x").cloned())
            .map(|x| serde_json::to_value(x).expect("toml value"))
            .unwrap_or_else(|| serde_json::Value::String(val.to_string()));
        let obj = v.as_object_mut().expect("config is an object");
        if !obj.contains_key(k) {
            bail!(
                "--set {k}: unknown hyperparameter (known: {})",
                obj.keys().cloned().collect::<Vec<_>>().join(", ")
            );
        }
        obj.insert(k.to_string(), parsed);
    }
    let out: AgentConfig = serde_json::from_value(v).context("--set: invalid value")?;
    out.validate()?;
    Ok(out)
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let device = parse_device(&args.knobs.device)?;
    tch::set_num_threads(args.knobs.torch_threads);
    let (dir, cfg, resume) = match &args.resume {
        Some(dir) => {
            let mut cfg =
                run_dir::read_config(dir).with_context(|| format!("resuming {}", dir.display()))?;
            if let Some(e) = args.episodes {
                cfg.episodes = e;
            }
            if args.knobs.select_seeds.is_some() && args.knobs.select(&cfg)? != cfg.select {
                bail!("--select-seeds: the run in {} was started with another selection (or none); a run's selection is fixed at its start (`agdrp select --run DIR` evaluates its checkpoints on other seeds)", dir.display());
            }
            if let Some(sel) = &cfg.select {
                sel.validate(&cfg)
                    .map_err(|e| anyhow::anyhow!("--episodes {}: {e}", cfg.episodes))?;
            }
            (dir.clone(), cfg, true)
        }
        None => {
            let dir = args
                .out
                .clone()
                .expect("clap requires --out without --resume");
            let scenario = load_scenario(&args.scenario)?;
            let mut agent = match &args.agent_config {
                Some(p) => {
                    let text = std::fs::read_to_string(p)
                        .with_context(|| format!("reading {}", p.display()))?;
                    toml::from_str(&text)
                        .with_context(|| format!("agent config {}", p.display()))?
                }
                None => AgentConfig::default(),
            };
            agent.algo = args.algo;
            agent.seed = args.seed;
            let mut agent = args
                .knobs
                .apply_to_agent(apply_overrides(&agent, &args.knobs.set)?, args.encoding)?;
            if let Some(rc) =
                args.knobs
                    .route_critic(args.algo, args.objective, args.encoding, true)?
            {
                agent.route_critic = Some(rc);
            }
            // One set through --agent-config or --set must fit the run as the flag's does.
            if agent.route_critic.is_some()
                && (!args.encoding.is_per_cv() || args.objective != Objective::Agdrp)
            {
                bail!("route_critic needs --encoding per-vehicle or per-link and --objective agdrp (the route reward is a per-vehicle reward without its AoI terms)");
            }
            let (progress_shaping, idle_transitions_per_step) = args.knobs.per_vehicle()?;
            if args.objective == Objective::Agdrp && scenario.reward.w_aoi <= 0.0 {
                bail!(
                    "--objective agdrp needs reward.w_aoi > 0 in scenario {}",
                    scenario.name
                );
            }
            let mut cfg = TrainConfig {
                objective: args.objective,
                encoding: args.encoding,
                episodes: args.episodes.unwrap_or(1000),
                steps_per_episode: args.steps_per_episode,
                checkpoint_every: args.checkpoint_every,
                vary_seed: args.vary_seed,
                scenario_sha256: scenario_sha256(&scenario),
                scenario,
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
            (dir, cfg, false)
        }
    };
    let env = crate::sim::Environment::new(cfg.effective_scenario())?;
    let (obs_dim, act_dim) = cfg.encoding.dims(&env);
    let agent_cfg = cfg.agent_for(env.network());
    drop(env);
    let agent = build_agent(&agent_cfg, obs_dim, act_dim, device)?;
    let mut t = Trainer::new(cfg.clone(), agent)?;
    if resume {
        run_dir::restore(&dir, &mut t).with_context(|| format!("restoring {}", dir.display()))?;
        eprintln!(
            "resuming {} at episode {} of {}",
            dir.display(),
            t.episode,
            cfg.episodes
        );
    } else {
        run_dir::init(&dir, &cfg)?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.episodes)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} episodes  {msg}  [{elapsed_precise}, ETA {eta}]",
        )
        .expect("template"),
    );
    bar.set_position(t.episode);
    let outcome = session::train(&dir, &mut t, &stop, device, |event| {
        let log = match event {
            TrainEvent::Episode(log) => log,
            TrainEvent::Selected(e, best) => {
                let msg = selection_line(e, best);
                bar.println(&msg);
                if args.quiet {
                    eprintln!("{msg}");
                }
                return;
            }
        };
        let msg = format!(
            "ep {} reward {:.4}/step  AoI {:.2} slots  TT {:.1} s  arrived {}  {:.0} upd/s",
            log.episode,
            log.mean_reward,
            log.mean_aoi_slots,
            log.mean_vehicle_travel_time_s,
            log.arrived,
            log.updates_per_s
        );
        if args.quiet {
            eprintln!("{msg}");
        }
        bar.set_message(msg);
        bar.set_position(log.episode);
    })?;
    if outcome == TrainOutcome::Interrupted {
        bar.abandon_with_message("interrupted");
        eprintln!(
            "checkpoint saved in {}; continue with --resume {}",
            dir.display(),
            dir.display()
        );
        return Ok(());
    }
    bar.finish();
    println!(
        "trained {} episodes; policy: {}",
        t.episode,
        dir.join("policy.safetensors").display()
    );
    let selection = match cfg.select {
        Some(_) => crate::agent::select::read_selection(&dir)?,
        None => None,
    };
    if let Some(b) = selection.and_then(|s| s.best) {
        println!(
            "best checkpoint on the selection seeds: episode {} ({}): {}",
            b.episode,
            b.policy,
            dir.join("best.safetensors").display()
        );
    }
    Ok(())
}

/// One line per checkpoint evaluation.
pub fn selection_line(e: &CheckpointEval, best: bool) -> String {
    format!(
        "selection: episode {}  return {:.1}  TT {:.1} s  AoI {:.2} slots  arrived {:.1}%{}",
        e.episode,
        e.mean_return,
        e.mean_vehicle_travel_time_s,
        e.mean_aoi_slots,
        100.0 * e.arrival_rate,
        if best { "  (best so far)" } else { "" }
    )
}
