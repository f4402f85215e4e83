//! `agdrp evaluate`: a policy (file, TorchScript, or analytic `router+scheduler`) over seeds.

use super::load_scenario;
use crate::agent::evaluation::{AuditFigures, Evaluation, RouteAuditSummary, SeedAudit};
use crate::agent::learned::LearnedPolicy;
use crate::agent::torch::parse_device;
use crate::policy::ablation::Ablation;
use crate::policy::audit::{AuditCounts, AuditHandle, RouteAudit};
use crate::policy::decode::RouteGuard;
use crate::policy::{analytic, router_by_name, scheduler_with, Policy, ROUTERS, SCHEDULERS};
use crate::sim::{run_episode, Environment, Scenario};
use anyhow::{bail, Context};
use clap::builder::PossibleValuesParser;
use clap::Args;
use std::path::Path;

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// Policy file (`.safetensors`), TorchScript actor (`.pt`), or `ROUTER+SCHEDULER`.
    #[arg(long)]
    pub policy: String,
    /// Scenario file or built-in name.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Seeds: `A..B` (inclusive) or a comma list.
    #[arg(long, default_value = "1..20", value_parser = parse_seeds)]
    pub seeds: Seeds,
    /// Print exactly one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Compute device for learned policies.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Replace the policy's next hops with this analytic router's (ablates a learned
    /// policy's routing head).
    #[arg(long, value_parser = PossibleValuesParser::new(ROUTERS))]
    pub router: Option<String>,
    /// Replace the policy's RB grants with this analytic scheduler's (ablates a learned
    /// policy's RB head).
    #[arg(long, value_parser = PossibleValuesParser::new(SCHEDULERS))]
    pub scheduler: Option<String>,
    /// Also count where the policy's next hops depart from Dijkstra on T̂ and whether each
    /// departure was truly cheaper (`route_audit` in the JSON; docs/RESULTS.md).
    #[arg(long)]
    pub route_audit: bool,
    /// Override a residual policy file's route guard: `downhill` admits only next hops nearer
    /// the destination under the decoding's base costs, `none` every legal one
    /// (docs/TRAINING.md, "Route guard"). Default: the file's.
    #[arg(long)]
    pub route_guard: Option<RouteGuard>,
}

pub use crate::sim::{parse_seeds, Seeds};

/// Builds a policy from `--policy` for `scenario`, with `guard` overriding a learned
/// policy's route guard (and said so in the returned note).
pub fn load_policy(
    spec: &str,
    scenario: &Scenario,
    env: &Environment,
    device: &str,
    guard: Option<RouteGuard>,
) -> anyhow::Result<(Box<dyn Policy>, Option<String>)> {
    if let Some((router, scheduler)) = spec.split_once('+') {
        if !Path::new(spec).exists() {
            if let Some(g) = guard {
                bail!("--route-guard {g}: {spec} is an analytic policy (a route guard needs a residual learned policy)");
            }
            let p = scenario.policy.router_params();
            return Ok((
                Box::new(analytic(
                    router,
                    scheduler,
                    env.network(),
                    p,
                    scenario.seed,
                )?),
                None,
            ));
        }
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!("policy {spec:?}: no such file (and not ROUTER+SCHEDULER)");
    }
    let device = parse_device(device)?;
    let mut p = LearnedPolicy::load(path, scenario, env.network(), device)
        .with_context(|| format!("loading policy {spec}"))?;
    let mut note = p.note.clone();
    if let Some(g) = guard {
        let file = p.route_guard();
        p.set_route_guard(g).map_err(anyhow::Error::msg)?;
        let says = format!("route guard {g} (--route-guard; the file's is {file})");
        note = Some(match note {
            Some(n) => format!("{n}; {says}"),
            None => says,
        });
    }
    Ok((Box::new(p), note))
}

/// Runs `policy` on every seed and averages. With `audit` (the handle of a [`RouteAudit`]
/// around `policy`), the summary gains `route_audit`: its counts over all seeds, and per seed.
pub fn evaluate(
    env: &mut Environment,
    policy: &mut dyn Policy,
    seeds: &[u64],
    note: Option<String>,
    audit: Option<&AuditHandle>,
) -> anyhow::Result<Evaluation> {
    let mut runs = Vec::new();
    let (mut total, mut audits) = (AuditCounts::default(), Vec::new());
    for &s in seeds {
        runs.push(run_episode(env, policy, s)?);
        if let Some(h) = audit {
            let c = h.take();
            total.add(&c);
            audits.push(SeedAudit {
                seed: s,
                figures: AuditFigures::of(&c)?,
            });
        }
    }
    let mut e = Evaluation::from_runs(env.scenario(), policy.name(), seeds, note, runs);
    if let Some(h) = audit {
        e.route_audit = Some(RouteAuditSummary {
            reference: h.reference.to_string(),
            figures: AuditFigures::of(&total)?,
            per_seed: audits,
        });
    }
    Ok(e)
}

pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let scenario = load_scenario(&args.scenario)?;
    let mut env = Environment::new(scenario.clone()).context("building the environment")?;
    let (mut policy, note) = load_policy(
        &args.policy,
        &scenario,
        &env,
        &args.device,
        args.route_guard,
    )?;
    if args.router.is_some() || args.scheduler.is_some() {
        let p = scenario.policy.router_params();
        let router = (args.router.as_deref())
            .map(|r| router_by_name(r, env.network(), p))
            .transpose()?;
        let scheduler = (args.scheduler.as_deref())
            .map(|s| scheduler_with(s, scenario.seed, p))
            .transpose()?;
        policy = Box::new(Ablation::new(policy, router, scheduler));
    }
    let audit = if args.route_audit {
        let reference = router_by_name(
            "travel-time",
            env.network(),
            scenario.policy.router_params(),
        )?;
        let (a, handle) = RouteAudit::new(policy, reference);
        policy = Box::new(a);
        Some(handle)
    } else {
        None
    };
    if let Some(n) = &note {
        eprintln!("note: {n}");
    }
    let v = evaluate(
        &mut env,
        policy.as_mut(),
        &args.seeds.0,
        note,
        audit.as_ref(),
    )?;
    if args.json {
        println!("{}", v.to_json());
    } else {
        println!(
            "policy {}  scenario {}  {} seeds",
            v.policy,
            scenario.name,
            args.seeds.0.len()
        );
        println!(
            "  mean AoI            {:>9.3} ± {:.3} slots   (bound {:.3})",
            v.mean_aoi_slots, v.mean_aoi_slots_ci95, v.aoi_bound_slots
        );
        println!(
            "  road travel time    {:>9.2} ± {:.2} s",
            v.mean_road_travel_time_s, v.mean_road_travel_time_s_ci95
        );
        println!(
            "  vehicle travel time {:>9.2} ± {:.2} s",
            v.mean_vehicle_travel_time_s, v.mean_vehicle_travel_time_s_ci95
        );
        println!("  arrived             {:>9.1}%", 100.0 * v.arrival_rate);
        println!(
            "  reward              {:>9.4} ± {:.4} per step",
            v.mean_reward, v.mean_reward_ci95
        );
        if let Some(a) = &v.route_audit {
            let g = &a.figures;
            println!(
                "  off Dijkstra on T̂   {:>9.1}% of {} hops; of those {:.1}% truly cheaper, {:.1}% dearer, mean true cost {:+.1}%",
                100.0 * g.deviation_rate,
                g.decisions,
                100.0 * g.truly_cheaper_share,
                100.0 * g.truly_dearer_share,
                100.0 * (g.mean_true_log_ratio.exp() - 1.0)
            );
        }
    }
    Ok(())
}
