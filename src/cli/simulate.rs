//! `agdrp simulate`: one episode (readable or `--json`), or `--compare` for the whole table.

use super::load_scenario;
use crate::policy::{analytic, RouterParams, ROUTERS, SCHEDULERS};
use crate::sim::fcd::{whole_slots, FcdWriter};
use crate::sim::metrics::write_trace_csv;
use crate::sim::runner::mean_ci95;
use crate::sim::runner::run_episode_observed;
use crate::sim::tripinfo::TripinfoWriter;
use crate::sim::{run_episode, Environment, RunSummary};
use anyhow::Context;
use clap::builder::PossibleValuesParser;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario file, or a built-in name (see `agdrp list`).
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Router.
    #[arg(long, default_value = "aoi-aware", value_parser = PossibleValuesParser::new(ROUTERS))]
    pub router: String,
    /// RB scheduler.
    #[arg(long, default_value = "round-robin", value_parser = PossibleValuesParser::new(SCHEDULERS))]
    pub scheduler: String,
    /// Episode seed (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print exactly one JSON object (with --compare: one object with a `rows` array).
    #[arg(long)]
    pub json: bool,
    /// Write a per-slot trace as CSV.
    #[arg(long, value_name = "FILE.csv", conflicts_with = "compare")]
    pub trace: Option<PathBuf>,
    /// Run every router × scheduler on the same seeds and print one table.
    #[arg(long)]
    pub compare: bool,
    /// A learned policy (`.safetensors` policy file or `.pt` TorchScript) instead of
    /// --router/--scheduler.
    #[arg(long, conflicts_with = "compare")]
    pub policy: Option<String>,
    /// With --compare: the number of seeds (seed, seed+1, …).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub seeds: u64,
    /// With --policy: override a residual policy file's route guard (`none`, `downhill`; as
    /// `agdrp evaluate --route-guard`).
    #[arg(long, requires = "policy")]
    pub route_guard: Option<crate::policy::decode::RouteGuard>,
    /// Write the run's floating car data in SUMO's FCD format (`fcd_file.xsd`: a timestep
    /// per written slot, every CV's x, y, angle, speed, edge, lane and pos; docs/SUMO.md).
    #[arg(long, value_name = "FILE.xml", conflicts_with = "compare")]
    pub fcd: Option<PathBuf>,
    /// With --fcd: seconds between timesteps (SUMO's `--device.fcd.period`), a whole number
    /// of slots. Default: every slot.
    #[arg(long, value_name = "SECONDS", requires = "fcd")]
    pub fcd_period: Option<f64>,
    /// Write a `<tripinfo>` per journey that arrived, in SUMO's tripinfo format
    /// (`tripinfo_file.xsd`; a trip file's trips under their own ids), for comparing the run
    /// with SUMO's (docs/SUMO.md).
    #[arg(long, value_name = "FILE.xml", conflicts_with = "compare")]
    pub tripinfo: Option<PathBuf>,
    /// Write each road's realised travel time as CSV (`road,from,to,traversals,
    /// mean_travel_time_s`; both directions together; roads never traversed left out).
    #[arg(long, value_name = "FILE.csv", conflicts_with = "compare")]
    pub road_times: Option<PathBuf>,
}

/// The run's per-road realised travel times as CSV, a road a line (never traversed: none).
fn write_road_times(env: &Environment, mut out: impl Write) -> std::io::Result<()> {
    let net = env.network();
    writeln!(out, "road,from,to,traversals,mean_travel_time_s")?;
    let times = env.road_travel_times_s();
    for (r, (t, n)) in times.iter().zip(env.road_traversals()).enumerate() {
        let Some(t) = t else { continue };
        let road = crate::model::RoadId::from_index(r);
        let link = net.link(net.road_links(road)[0]);
        let name = |m| csv_field(&net.intersection(m).name);
        let road = csv_field(net.road_name(road));
        writeln!(
            out,
            "{road},{},{},{n},{t:.3}",
            name(link.from),
            name(link.to)
        )?;
    }
    out.flush()
}

/// A name as one CSV field: quoted (RFC 4180) when it holds a comma, quote or line break.
fn csv_field(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}

/// `--fcd-period` in slots of `slot_ms` ([`whole_slots`]), or why not.
pub fn fcd_period_slots(period_s: Option<f64>, slot_ms: f64) -> anyhow::Result<u64> {
    let Some(s) = period_s else { return Ok(1) };
    whole_slots(s, slot_ms).ok_or_else(|| {
        anyhow::anyhow!(
            "--fcd-period {s}: must be a positive whole number of slots ({slot_ms} ms each)"
        )
    })
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let scenario = load_scenario(&args.scenario)?;
    let seed = args.seed.unwrap_or(scenario.seed);
    let params = scenario.policy.router_params();
    let mut env = Environment::new(scenario.clone()).context("building the environment")?;
    if args.compare {
        return compare(&mut env, seed, args.seeds, params, args.json);
    }
    env.set_trace(args.trace.is_some());
    let mut policy: Box<dyn crate::policy::Policy> = match &args.policy {
        Some(spec) => {
            let (p, note) =
                super::evaluate::load_policy(spec, &scenario, &env, "cpu", args.route_guard)?;
            if let Some(n) = note {
                eprintln!("note: {n}");
            }
            p
        }
        None => Box::new(analytic(
            &args.router,
            &args.scheduler,
            env.network(),
            params,
            seed,
        )?),
    };
    let create = |path: &PathBuf, what: &str| {
        std::fs::File::create(path)
            .map(std::io::BufWriter::new)
            .with_context(|| format!("creating {what} file {}", path.display()))
    };
    let mut fcd = match &args.fcd {
        Some(path) => {
            let period = fcd_period_slots(args.fcd_period, scenario.slot_ms)?;
            let w = FcdWriter::new(create(path, "FCD")?, period)
                .with_context(|| format!("writing FCD file {}", path.display()))?;
            Some((w, path))
        }
        None => None,
    };
    let mut trips = match &args.tripinfo {
        Some(path) => {
            let w = TripinfoWriter::new(create(path, "tripinfo")?)
                .with_context(|| format!("writing tripinfo file {}", path.display()))?;
            Some((w, path))
        }
        None => None,
    };
    let summary = run_episode_observed(&mut env, policy.as_mut(), seed, &mut |e| {
        if let Some((w, _)) = fcd.as_mut() {
            w.slot(e)?;
        }
        if let Some((w, _)) = trips.as_mut() {
            w.slot(e)?;
        }
        Ok(())
    })?;
    if let Some((w, path)) = fcd {
        w.finish()
            .with_context(|| format!("writing FCD file {}", path.display()))?;
    }
    if let Some((w, path)) = trips {
        w.finish()
            .with_context(|| format!("writing tripinfo file {}", path.display()))?;
    }
    if let Some(path) = &args.road_times {
        write_road_times(&env, create(path, "road times")?)
            .with_context(|| format!("writing road times {}", path.display()))?;
    }
    if let Some(path) = &args.trace {
        let f = std::fs::File::create(path)
            .with_context(|| format!("creating trace {}", path.display()))?;
        let rows = env.trace().unwrap_or_default();
        write_trace_csv(rows, env.scenario().slot_ms, std::io::BufWriter::new(f))
            .with_context(|| format!("writing trace {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_summary(&summary);
    }
    Ok(())
}

fn print_summary(s: &RunSummary) {
    let m = &s.metrics;
    println!(
        "scenario {}  policy {}  seed {}",
        s.scenario, s.policy, s.seed
    );
    println!(
        "  vehicles            {:>10}   arrived {} ({:.1}%)",
        m.vehicles,
        m.arrived,
        100.0 * m.arrival_rate
    );
    println!(
        "  steps               {:>10}   ({} ms slots, {:.1} s simulated)",
        m.steps,
        m.slot_ms,
        m.steps as f64 * m.slot_ms / 1000.0
    );
    println!(
        "  mean AoI            {:>10.3} slots = {:.1} ms   (bound {:.3} slots)",
        m.mean_aoi_slots, m.mean_aoi_ms, m.aoi_bound_slots
    );
    println!(
        "  road travel time    {:>10.2} s   (mean over {} roads traversed)",
        m.mean_road_travel_time_s, m.roads_traversed
    );
    println!(
        "  vehicle travel time {:>10.2} s",
        m.mean_vehicle_travel_time_s
    );
    println!(
        "  reward              {:>10.4} per step  ({:.1} total)",
        m.mean_reward, m.total_reward
    );
    println!("  RB utilisation      {:>10.1}%", 100.0 * m.rb_utilisation);
    if let Some(i) = &m.incidents {
        println!(
            "  incidents           {:>10}   ({} started, {} seen by the BS, {} next hops onto a \
             road under one)",
            i.incidents, i.incidents_started, i.incidents_detected, i.incident_entries
        );
    }
    println!(
        "  speed               {:>10.0} steps/s  ({:.3} s wall)",
        s.steps_per_s, s.wall_s
    );
}

#[derive(serde::Serialize)]
struct CompareRow {
    router: &'static str,
    scheduler: &'static str,
    seeds: Vec<u64>,
    mean_aoi_slots: f64,
    mean_aoi_slots_ci95: f64,
    mean_road_travel_time_s: f64,
    mean_road_travel_time_s_ci95: f64,
    mean_vehicle_travel_time_s: f64,
    mean_vehicle_travel_time_s_ci95: f64,
    arrival_rate: f64,
    mean_reward: f64,
    mean_reward_ci95: f64,
    steps_per_s: f64,
}

fn compare(
    env: &mut Environment,
    seed: u64,
    n: u64,
    params: RouterParams,
    json: bool,
) -> anyhow::Result<()> {
    let seeds: Vec<u64> = (seed..seed + n).collect();
    let mut rows = Vec::new();
    for router in ROUTERS {
        for scheduler in SCHEDULERS {
            let mut runs = Vec::new();
            for &s in &seeds {
                let mut p = analytic(router, scheduler, env.network(), params, s)?;
                runs.push(run_episode(env, &mut p, s)?);
            }
            let col =
                |f: fn(&RunSummary) -> f64| mean_ci95(&runs.iter().map(f).collect::<Vec<_>>());
            let aoi = col(|r| r.metrics.mean_aoi_slots);
            let road = col(|r| r.metrics.mean_road_travel_time_s);
            let veh = col(|r| r.metrics.mean_vehicle_travel_time_s);
            let rew = col(|r| r.metrics.mean_reward);
            rows.push(CompareRow {
                router,
                scheduler,
                seeds: seeds.clone(),
                mean_aoi_slots: aoi.0,
                mean_aoi_slots_ci95: aoi.1,
                mean_road_travel_time_s: road.0,
                mean_road_travel_time_s_ci95: road.1,
                mean_vehicle_travel_time_s: veh.0,
                mean_vehicle_travel_time_s_ci95: veh.1,
                arrival_rate: col(|r| r.metrics.arrival_rate).0,
                mean_reward: rew.0,
                mean_reward_ci95: rew.1,
                steps_per_s: col(|r| r.steps_per_s).0,
            });
        }
    }
    let sc = env.scenario();
    if json {
        let out = serde_json::json!({
            "scenario": sc.name,
            "vehicles": sc.fleet.vehicles,
            "slot_ms": sc.slot_ms,
            "aoi_bound_slots": sc.aoi_bound_slots(),
            "rows": rows,
        });
        println!("{out}");
        return Ok(());
    }
    let mut o = std::io::stdout().lock();
    writeln!(
        o,
        "scenario {} — {} CVs, {} RBs, {} ms slots, seeds {}..={}; mean ± 95% CI over seeds",
        sc.name,
        sc.fleet.vehicles,
        sc.radio.rbs,
        sc.slot_ms,
        seeds[0],
        seeds[seeds.len() - 1]
    )?;
    writeln!(
        o,
        "AoI bound (V/N − 1)/2 = {:.3} slots\n",
        sc.aoi_bound_slots()
    )?;
    writeln!(
        o,
        "{:<19} {:<14} {:>16} {:>17} {:>19} {:>8} {:>17}",
        "router",
        "scheduler",
        "AoI (slots)",
        "road TT (s)",
        "vehicle TT (s)",
        "arrived",
        "reward/step"
    )?;
    for r in &rows {
        writeln!(o, "{:<19} {:<14} {:>8.3} ± {:<5.3} {:>8.2} ± {:<6.2} {:>9.2} ± {:<7.2} {:>7.1}% {:>8.4} ± {:<6.4}",
            r.router, r.scheduler, r.mean_aoi_slots, nan0(r.mean_aoi_slots_ci95), r.mean_road_travel_time_s,
            nan0(r.mean_road_travel_time_s_ci95), r.mean_vehicle_travel_time_s, nan0(r.mean_vehicle_travel_time_s_ci95),
            100.0 * r.arrival_rate, r.mean_reward, nan0(r.mean_reward_ci95))?;
    }
    let best = rows
        .iter()
        .filter(|r| r.router != "oracle")
        .max_by(|a, b| a.mean_reward.total_cmp(&b.mean_reward));
    if let Some(b) = best {
        writeln!(
            o,
            "\nbest deployable analytic policy by reward: {} + {}",
            b.router, b.scheduler
        )?;
    }
    Ok(())
}

fn nan0(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}
