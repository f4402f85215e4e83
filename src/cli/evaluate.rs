//! `agdrp evaluate`: a policy (file, TorchScript, or analytic `router+scheduler`) over seeds.

use super::load_scenario;
use crate::agent::learned::LearnedPolicy;
use crate::agent::torch::parse_device;
use crate::policy::ablation::Ablation;
use crate::policy::audit::{AuditCounts, AuditHandle, RouteAudit};
use crate::policy::decode::RouteGuard;
use crate::policy::{analytic, router_by_name, scheduler_by_name, Policy, ROUTERS, SCHEDULERS};
use crate::sim::runner::mean_ci95;
use crate::sim::{run_episode, Environment, RunSummary, Scenario};
use anyhow::{bail, Context};
use clap::builder::PossibleValuesParser;
use clap::Args;
use serde::Serialize;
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

#[derive(Serialize)]
struct Evaluation {
    scenario: String,
    policy: String,
    seeds: Vec<u64>,
    note: Option<String>,
    vehicles: usize,
    arrived: f64,
    arrival_rate: f64,
    steps: f64,
    slot_ms: f64,
    mean_aoi_slots: f64,
    mean_aoi_slots_ci95: f64,
    mean_aoi_ms: f64,
    aoi_bound_slots: f64,
    mean_road_travel_time_s: f64,
    mean_road_travel_time_s_ci95: f64,
    mean_vehicle_travel_time_s: f64,
    mean_vehicle_travel_time_s_ci95: f64,
    total_reward: f64,
    mean_reward: f64,
    mean_reward_ci95: f64,
    wall_s: f64,
    steps_per_s: f64,
    per_seed: Vec<RunSummary>,
}

/// Runs `policy` on every seed and averages. With `audit` (the handle of a [`RouteAudit`]
/// around `policy`), the output gains `route_audit`: its counts over all seeds, and per seed.
pub fn evaluate(
    env: &mut Environment,
    policy: &mut dyn Policy,
    seeds: &[u64],
    note: Option<String>,
    audit: Option<&AuditHandle>,
) -> anyhow::Result<serde_json::Value> {
    let mut runs = Vec::new();
    let (mut total, mut audits) = (AuditCounts::default(), Vec::new());
    for &s in seeds {
        runs.push(run_episode(env, policy, s)?);
        if let Some(h) = audit {
            let c = h.take();
            total.add(&c);
            let mut r = c.report();
            r["seed"] = s.into();
            audits.push(r);
        }
    }
    let col = |f: fn(&RunSummary) -> f64| mean_ci95(&runs.iter().map(f).collect::<Vec<_>>());
    let sc = env.scenario();
    let aoi = col(|r| r.metrics.mean_aoi_slots);
    let road = col(|r| r.metrics.mean_road_travel_time_s);
    let veh = col(|r| r.metrics.mean_vehicle_travel_time_s);
    let rew = col(|r| r.metrics.mean_reward);
    let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
    let steps: f64 = runs.iter().map(|r| r.metrics.steps as f64).sum();
    let e = Evaluation {
        scenario: sc.name.clone(),
        policy: policy.name(),
        seeds: seeds.to_vec(),
        note,
        vehicles: sc.fleet.vehicles,
        arrived: col(|r| r.metrics.arrived as f64).0,
        arrival_rate: col(|r| r.metrics.arrival_rate).0,
        steps: steps / runs.len() as f64,
        slot_ms: sc.slot_ms,
        mean_aoi_slots: aoi.0,
        mean_aoi_slots_ci95: aoi.1,
        mean_aoi_ms: aoi.0 * sc.slot_ms,
        aoi_bound_slots: sc.aoi_bound_slots(),
        mean_road_travel_time_s: road.0,
        mean_road_travel_time_s_ci95: road.1,
        mean_vehicle_travel_time_s: veh.0,
        mean_vehicle_travel_time_s_ci95: veh.1,
        total_reward: col(|r| r.metrics.total_reward).0,
        mean_reward: rew.0,
        mean_reward_ci95: rew.1,
        wall_s: wall,
        steps_per_s: if wall > 0.0 {
            steps / wall
        } else {
            f64::INFINITY
        },
        per_seed: runs,
    };
    let mut v = serde_json::to_value(e)?;
    if let Some(h) = audit {
        let mut a = total.report();
        a["reference"] = h.reference.into();
        a["per_seed"] = audits.into();
        v["route_audit"] = a;
    }
    Ok(v)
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
            .map(|s| scheduler_by_name(s, scenario.seed))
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
        println!("{v}");
    } else {
        let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "policy {}  scenario {}  {} seeds",
            v["policy"].as_str().unwrap_or(""),
            scenario.name,
            args.seeds.0.len()
        );
        println!(
            "  mean AoI            {:>9.3} ± {:.3} slots   (bound {:.3})",
            f("mean_aoi_slots"),
            f("mean_aoi_slots_ci95"),
            f("aoi_bound_slots")
        );
        println!(
            "  road travel time    {:>9.2} ± {:.2} s",
            f("mean_road_travel_time_s"),
            f("mean_road_travel_time_s_ci95")
        );
        println!(
            "  vehicle travel time {:>9.2} ± {:.2} s",
            f("mean_vehicle_travel_time_s"),
            f("mean_vehicle_travel_time_s_ci95")
        );
        println!("  arrived             {:>9.1}%", 100.0 * f("arrival_rate"));
        println!(
            "  reward              {:>9.4} ± {:.4} per step",
            f("mean_reward"),
            f("mean_reward_ci95")
        );
        if let Some(a) = v.get("route_audit") {
            let g = |k: &str| a[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "  off Dijkstra on T̂   {:>9.1}% of {} hops; of those {:.1}% truly cheaper, {:.1}% dearer, mean true cost {:+.1}%",
                100.0 * g("deviation_rate"),
                a["decisions"],
                100.0 * g("truly_cheaper_share"),
                100.0 * g("truly_dearer_share"),
                100.0 * (g("mean_true_log_ratio").exp() - 1.0)
            );
        }
    }
    Ok(())
}
