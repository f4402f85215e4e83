//! The `agdrp` command line (clap). `main.rs` only calls [`main`].

pub mod cells;
pub mod evaluate;
pub mod experiment;
pub mod loadgen;
pub mod migrate;
pub mod network;
pub mod select;
pub mod serve;
pub mod serve_cluster;
pub mod serve_limits;
mod simulate;
pub mod sweep;
pub mod train;

use crate::sim::Scenario;
use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::Path;

/// AoI-guaranteed dynamic route planning for connected vehicles.
#[derive(Debug, Parser)]
#[command(name = "agdrp", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario through the simulator with an analytic router and scheduler.
    Simulate(simulate::SimulateArgs),
    /// Train a DDPG or SAC policy.
    Train(train::TrainArgs),
    /// Evaluate a policy over seeds.
    Evaluate(evaluate::EvaluateArgs),
    /// Train DDPG and SAC (AGDRP and travel-time), evaluate them against the analytic
    /// policies, and write the summary, report and the paper's Figs. 3–6.
    Experiment(experiment::ExperimentArgs),
    /// Evaluate a training run's checkpoints on held-out seeds and keep the best.
    Select(select::SelectArgs),
    /// Evaluate policies while one scenario parameter takes several values; JSON and figures.
    Sweep(sweep::SweepArgs),
    /// Run the base-station server (gRPC) until SIGINT/SIGTERM.
    Serve(Box<serve::ServeArgs>),
    /// Drive a running server with the simulator's fleet as real gRPC clients.
    Loadgen(loadgen::LoadgenArgs),
    /// Apply the database schema migrations (SQLite file or PostgreSQL) and exit.
    Migrate(migrate::MigrateArgs),
    /// Road networks: `network import` converts a SUMO `.net.xml` to the JSON format.
    Network(network::NetworkArgs),
    /// List the built-in scenarios, routers and schedulers.
    List,
}

/// Scenarios compiled into the binary, usable by name anywhere a scenario file is expected.
pub const BUILTIN_SCENARIOS: [(&str, &str); 8] = [
    ("paper", include_str!("../../scenarios/paper.toml")),
    ("paper-1ms", include_str!("../../scenarios/paper-1ms.toml")),
    ("tiny", include_str!("../../scenarios/tiny.toml")),
    ("congested", include_str!("../../scenarios/congested.toml")),
    (
        "city-20x20",
        include_str!("../../scenarios/city-20x20.toml"),
    ),
    ("incidents", include_str!("../../scenarios/incidents.toml")),
    (
        "incidents-probe",
        include_str!("../../scenarios/incidents-probe.toml"),
    ),
    (
        "city-incidents",
        include_str!("../../scenarios/city-incidents.toml"),
    ),
];

/// Loads a scenario from a path, or by built-in name when no such file exists.
pub fn load_scenario(spec: &str) -> anyhow::Result<Scenario> {
    let path = Path::new(spec);
    if path.exists() {
        return Scenario::load(path).with_context(|| format!("scenario {spec}"));
    }
    match BUILTIN_SCENARIOS.iter().find(|(n, _)| *n == spec) {
        Some((_, text)) => Scenario::from_toml(text, Path::new("."))
            .with_context(|| format!("built-in scenario {spec}")),
        None => anyhow::bail!(
            "scenario {spec:?}: no such file, and not a built-in name (built-in: {})",
            BUILTIN_SCENARIOS.map(|(n, _)| n).join(", ")
        ),
    }
}

/// Runs the CLI; returns the process exit status on success.
pub fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    // One libtorch thread unless told otherwise (see docs/TRAINING.md); `train` has a flag.
    let threads = std::env::var("AGDRP_TORCH_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(1);
    tch::set_num_threads(threads);
    match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Train(args) => train::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::Select(args) => select::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Serve(args) => serve::run(*args),
        Command::Loadgen(args) => loadgen::run(args),
        Command::Migrate(args) => migrate::run(args),
        Command::Network(args) => network::run(args),
        Command::List => {
            println!(
                "scenarios:  {}",
                BUILTIN_SCENARIOS.map(|(n, _)| n).join(", ")
            );
            println!("routers:    {}", crate::policy::ROUTERS.join(", "));
            println!("schedulers: {}", crate::policy::SCHEDULERS.join(", "));
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_scenario_parses_and_builds_its_network() {
        for (name, _) in BUILTIN_SCENARIOS {
            let s = load_scenario(name).unwrap();
            s.build_network().unwrap();
        }
    }

    #[test]
    fn an_unknown_scenario_lists_the_builtin_names() {
        let e = load_scenario("no-such-scenario").unwrap_err().to_string();
        assert!(e.contains("paper") && e.contains("tiny"), "{e}");
    }

    #[test]
    fn serve_auto_takes_the_scenarios_policy_serve_and_an_explicit_policy_overrides_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, "name = \"s\"\n[policy]\nserve = \"travel-time\"\n").unwrap();
        let cfg = |extra: &[&str]| {
            let mut argv = vec!["agdrp", "serve", "--scenario", path.to_str().unwrap()];
            argv.extend_from_slice(extra);
            match Cli::try_parse_from(argv).unwrap().command {
                Command::Serve(a) => serve::config(&a).unwrap(),
                _ => unreachable!(),
            }
        };
        let auto = cfg(&[]);
        assert_eq!(
            (auto.router.as_str(), auto.policy.is_none()),
            ("travel-time", true)
        );
        let named = cfg(&["--policy", "aoi-aware"]);
        assert_eq!(named.router, "aoi-aware");
    }

    #[test]
    fn the_cli_definition_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
