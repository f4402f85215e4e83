//! `agdrp loadgen`: drive a running server with the simulator's fleet (see `crate::loadgen`).

use super::load_scenario;
use crate::loadgen::{LoadgenConfig, LoadgenReport};
use anyhow::Context;
use clap::Args;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct LoadgenArgs {
    /// The server's gRPC address, `http://host:port`.
    #[arg(long, env = "AGDRP_TARGET", default_value = "http://127.0.0.1:50051")]
    pub target: String,
    /// Scenario file or built-in name; must match the server's network.
    #[arg(long, env = "AGDRP_SCENARIO", default_value = "paper")]
    pub scenario: String,
    /// Fleet size (default: the scenario's).
    #[arg(long)]
    pub vehicles: Option<usize>,
    /// Stop after this long: `90`, `90s`, `1500ms`, `10m`, `1h` (default: until the fleet
    /// has arrived or the scenario's max_steps).
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<Duration>,
    /// Fleet seed (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// gRPC connections (default: one per 100 vehicles, at most 256).
    #[arg(long)]
    pub connections: Option<usize>,
    /// Fire reports as unary calls at their scheduled instants, latency from the schedule.
    #[arg(long)]
    pub open_loop: bool,
    /// Vehicle ids are PREFIX-0, PREFIX-1, … (default: lg<pid>).
    #[arg(long)]
    pub id_prefix: Option<String>,
    /// Keep the next-hop latencies of the first N slots apart (`next_hop_warmup`): every
    /// vehicle asks its first next hop in slot 0, a burst no real fleet makes.
    #[arg(long, default_value_t = 0)]
    pub warmup_slots: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// PEM CA that signed the server's certificate: speak TLS (the target is `https://`).
    #[arg(long)]
    pub tls_ca: Option<std::path::PathBuf>,
    /// PEM client certificate for mutual TLS (its SANs name the fleet's vehicle ids).
    #[arg(long, requires = "tls_key", requires = "tls_ca")]
    pub tls_cert: Option<std::path::PathBuf>,
    /// PEM key of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<std::path::PathBuf>,
    /// Server name to verify (default: the target's host).
    #[arg(long, requires = "tls_ca")]
    pub tls_domain: Option<String>,
    /// Append one line per trip start and end the server acknowledged to this file
    /// (`<ms> attach|arrived|detached <vehicle> <session>`): what the crash campaign checks
    /// the database against.
    #[arg(long)]
    pub journal: Option<std::path::PathBuf>,
    /// Ride out a server restart as vehicles would: wait for it (up to 60 s) and `Resume`
    /// every vehicle's trip from where it stands.
    #[arg(long)]
    pub resume: bool,
    /// Probe instead of a fleet: one vehicle (id: --id-prefix, default probe<pid>) on a
    /// connection of its own asks NextHop where it stands every --probe-interval and reports
    /// on each grant; prints each call's latency (default --duration 30s).
    #[arg(long, conflicts_with_all = ["rate", "churn", "open_loop", "journal"])]
    pub probe: bool,
    /// --probe: time between two NextHop calls.
    #[arg(long, value_parser = parse_duration, default_value = "50ms")]
    pub probe_interval: Duration,
    /// Open-loop overload instead of a fleet: NextHop requests fired at R per second over
    /// --connections (default 8), whatever the answers, round a pool of --pool vehicles;
    /// counts accepted, shed (by code) and timed out (default --duration 30s).
    #[arg(long, value_name = "R", conflicts_with_all = ["churn", "open_loop", "journal"])]
    pub rate: Option<f64>,
    /// --rate: each request's deadline (grpc-timeout, and the client's own bound).
    #[arg(long, value_parser = parse_duration, default_value = "1s")]
    pub deadline: Duration,
    /// --rate: vehicles attached for the requests to go round.
    #[arg(long, default_value_t = 1000)]
    pub pool: usize,
    /// Trip churn instead of a fleet: --vehicles (default 2000) attach, then detach, --window
    /// calls in flight over --connections (default 4); each phase's rate and latency.
    #[arg(long, conflicts_with_all = ["open_loop", "journal"])]
    pub churn: bool,
    /// --churn: calls in flight at once.
    #[arg(long, default_value_t = 64)]
    pub window: usize,
    /// A city of cells instead of one server: the gRPC address of every cell, by cell id,
    /// comma-separated (`http://h:50051,http://h:50052,…`; --target is then unused). Each
    /// vehicle attaches to the cell nearest its origin and follows the redirects of its
    /// handovers (docs/CLUSTER.md); needs --cells-plan.
    #[arg(long, value_delimiter = ',', requires = "cells_plan",
          conflicts_with_all = ["probe", "rate", "churn", "resume"])]
    pub cells: Vec<String>,
    /// --cells: the city's plan, as given to every cell's `serve --cells`.
    #[arg(long, requires = "cells")]
    pub cells_plan: Option<String>,
}

/// `90`, `90s`, `1500ms`, `10m`, `1h` → a duration.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let (num, unit) = match s.find(|c: char| !(c.is_ascii_digit() || c == '.')) {
        Some(i) => s.split_at(i),
        None => (s, "s"),
    };
    let n: f64 = num
        .parse()
        .map_err(|_| format!("{s:?} is not a duration (e.g. 90s, 1500ms, 10m, 1h)"))?;
    let secs = match unit {
        "ms" => n / 1000.0,
        "s" => n,
        "m" => n * 60.0,
        "h" => n * 3600.0,
        u => return Err(format!("{s:?}: unknown unit {u:?} (use ms, s, m or h)")),
    };
    Duration::try_from_secs_f64(secs)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| format!("{s:?} must be a positive duration"))
}

/// The standalone modes (`--probe`, `--rate`, `--churn`): their report, printed.
fn run_mode(args: LoadgenArgs, rt: &tokio::runtime::Runtime) -> anyhow::Result<()> {
    use crate::loadgen::{churn, probe, rate};
    let scenario = load_scenario(&args.scenario)?;
    let tls = args.tls_ca.map(|ca| crate::loadgen::ClientTls {
        ca,
        identity: args.tls_cert.zip(args.tls_key),
        domain: args.tls_domain,
    });
    if let Some(p) = &args.id_prefix {
        crate::api::convert::vehicle_id("--id-prefix", p)?;
    }
    let duration = args.duration.unwrap_or(Duration::from_secs(30));
    let print = |json: String, text: String| {
        if args.json {
            println!("{json}");
        } else {
            print!("{text}");
        }
    };
    if args.probe {
        let mut cfg = probe::ProbeConfig::new(args.target, scenario);
        cfg.tls = tls;
        cfg.interval = args.probe_interval;
        cfg.duration = duration;
        if let Some(p) = args.id_prefix {
            cfg.id = p;
        }
        let r = rt.block_on(probe::run(cfg))?;
        print(serde_json::to_string_pretty(&r)?, r.render());
    } else if let Some(rate) = args.rate {
        let mut cfg = rate::RateConfig::new(args.target, scenario, rate);
        cfg.tls = tls;
        cfg.duration = duration;
        cfg.deadline = args.deadline;
        cfg.pool = args.pool;
        cfg.connections = args.connections.unwrap_or(8).clamp(1, 256);
        if let Some(p) = args.id_prefix {
            cfg.id_prefix = p;
        }
        let r = rt.block_on(rate::run(cfg))?;
        print(serde_json::to_string_pretty(&r)?, r.render());
    } else {
        let mut cfg = churn::ChurnConfig::new(args.target, scenario);
        cfg.tls = tls;
        cfg.vehicles = args.vehicles.unwrap_or(2000);
        cfg.window = args.window;
        cfg.connections = args.connections.unwrap_or(4).clamp(1, 256);
        if let Some(p) = args.id_prefix {
            cfg.id_prefix = p;
        }
        let r = rt.block_on(churn::run(cfg))?;
        print(serde_json::to_string_pretty(&r)?, r.render());
    }
    Ok(())
}

pub fn run(args: LoadgenArgs) -> anyhow::Result<()> {
    if args.probe || args.rate.is_some() || args.churn {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .thread_name("agdrp-loadgen")
            .build()
            .context("starting the tokio runtime")?;
        return run_mode(args, &rt);
    }
    let scenario = load_scenario(&args.scenario)?;
    let city = match &args.cells_plan {
        Some(spec) => {
            let net = scenario.build_network()?;
            let plan = super::cells::load_cells(spec, &net, scenario.radio.rbs)?;
            if args.cells.len() != plan.len() {
                anyhow::bail!(
                    "--cells names {} addresses, but the plan {spec:?} has {} cells",
                    args.cells.len(),
                    plan.len()
                );
            }
            Some(crate::loadgen::city::City {
                targets: args.cells.clone(),
                plan: std::sync::Arc::new(plan),
            })
        }
        None => None,
    };
    let mut cfg = LoadgenConfig::new(args.target.clone(), scenario);
    cfg.city = city;
    cfg.vehicles = args.vehicles;
    cfg.duration = args.duration;
    cfg.seed = args.seed;
    cfg.connections = args.connections;
    cfg.open_loop = args.open_loop;
    cfg.warmup_slots = args.warmup_slots;
    cfg.journal = args.journal;
    cfg.resume = args.resume;
    cfg.tls = args.tls_ca.map(|ca| crate::loadgen::ClientTls {
        ca,
        identity: args.tls_cert.zip(args.tls_key),
        domain: args.tls_domain,
    });
    if let Some(p) = args.id_prefix {
        crate::api::convert::vehicle_id("--id-prefix", &p)?;
        cfg.id_prefix = p;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("agdrp-loadgen")
        .build()
        .context("starting the tokio runtime")?;
    let report: LoadgenReport = rt.block_on(crate::loadgen::run(cfg))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.render());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_duration;
    use std::time::Duration;

    #[test]
    fn durations_take_the_usual_units() {
        assert_eq!(parse_duration("90"), Ok(Duration::from_secs(90)));
        assert_eq!(parse_duration("1500ms"), Ok(Duration::from_millis(1500)));
        assert_eq!(parse_duration("10m"), Ok(Duration::from_secs(600)));
        assert_eq!(parse_duration("1h"), Ok(Duration::from_secs(3600)));
    }

    #[test]
    fn a_bad_duration_names_the_problem() {
        assert!(parse_duration("ten")
            .unwrap_err()
            .contains("not a duration"));
        assert!(parse_duration("5d").unwrap_err().contains("unknown unit"));
        assert!(parse_duration("0s").unwrap_err().contains("positive"));
    }
}
