//! Unit tests of learned policies: native and libtorch actors agree, and the shipped policy plays the same episodes through both.

use super::*;
use crate::agent::config::{AgentConfig, Algo};
use crate::agent::policy_file::PolicyFile;
use crate::agent::run_dir::policy_file;
use crate::agent::spec::{Objective, TrainConfig};
use crate::agent::torch::build_agent;
use crate::agent::train::Trainer;
use crate::model::rng::Rng;
use crate::policy::decode::RbDecoding;
use crate::sim::{run_episode, Environment};
use std::path::Path;

/// A policy file of a freshly initialised `algo` actor (hidden [64, 48]) for `encoding`
/// on a 12-CV scenario, and that scenario.
fn fresh_file(algo: Algo, encoding: EncodingKind) -> (PolicyFile, Scenario) {
    let scenario = Scenario::from_toml(
        "name = \"t\"\n[fleet]\nvehicles = 12\n[radio]\nrbs = 3\n",
        Path::new("."),
    )
    .expect("scenario");
    let cfg = TrainConfig {
        objective: Objective::Agdrp,
        encoding,
        episodes: 1,
        steps_per_episode: 10,
        checkpoint_every: 1,
        vary_seed: false,
        scenario_sha256: String::new(),
        scenario: scenario.clone(),
        agent: AgentConfig {
            algo,
            ddpg_actor_hidden: vec![64, 48],
            sac_actor_hidden: vec![64, 48],
            ..AgentConfig::default()
        },
        progress_shaping: 1.0,
        progress_potential: crate::policy::potential::ProgressPotential::FreeFlow,
        idle_transitions_per_step: None,
        aoi_credit: 0.0,
        rb_decoding: RbDecoding::AoiWeighted,
        route_decoding: RouteDecoding::Argmax,
        route_guard: RouteGuard::None,
        select: None,
    };
    let env = Environment::new(scenario.clone()).expect("environment");
    let (od, ad) = encoding.dims(&env);
    let agent = build_agent(&cfg.agent, od, ad, Device::Cpu).expect("agent");
    let t = Trainer::new(cfg, agent).expect("trainer");
    (policy_file(&t), scenario)
}

#[test]
fn on_cpu_a_policy_file_runs_natively_and_agrees_with_libtorch_to_rounding() {
    for algo in [Algo::Sac, Algo::Ddpg] {
        for encoding in [EncodingKind::PerVehicle, EncodingKind::Central] {
            let (file, scenario) = fresh_file(algo, encoding);
            let env = Environment::new(scenario.clone()).expect("environment");
            let load = || {
                LearnedPolicy::from_file(
                    &file,
                    Path::new("t"),
                    &scenario,
                    env.network(),
                    Device::Cpu,
                )
                .expect("loads")
            };
            let native = load();
            let mut torch = load();
            torch.use_libtorch();
            assert!(
                native.backend().starts_with("native"),
                "{}",
                native.backend()
            );
            assert_eq!(torch.backend(), "libtorch");
            let n = 37;
            let mut rng = Rng::new(3, 0);
            let x: Vec<f32> = (0..n * native.obs_dim)
                .map(|_| rng.uniform(-2.0, 2.0) as f32)
                .collect();
            let (a, b) = (
                native.forward(&x, n).unwrap(),
                torch.forward(&x, n).unwrap(),
            );
            assert_eq!(a.len(), b.len());
            let worst = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q).abs())
                .fold(0f32, f32::max);
            assert!(
                worst <= 1e-5,
                "{algo:?} {encoding:?}: max |native − libtorch| = {worst}"
            );
        }
    }
}

/// The shipped `paper` policy routes and schedules exactly as it does through libtorch
/// (checked on `tiny` here; docs/BENCHMARKS.md has the release binary's 20 `paper` seeds).
#[test]
fn the_shipped_paper_policy_plays_the_same_episodes_natively_and_through_libtorch() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("policies/sac-agdrp-per-vehicle-paper.safetensors");
    let scenario = crate::cli::load_scenario("tiny").expect("built-in scenario");
    let mut env = Environment::new(scenario.clone()).expect("environment");
    let mut native =
        LearnedPolicy::load(&path, &scenario, env.network(), Device::Cpu).expect("loads");
    let mut torch =
        LearnedPolicy::load(&path, &scenario, env.network(), Device::Cpu).expect("loads");
    torch.use_libtorch();
    let a = run_episode(&mut env, &mut native, 1001)
        .expect("runs")
        .metrics;
    let b = run_episode(&mut env, &mut torch, 1001)
        .expect("runs")
        .metrics;
    assert_eq!(a, b);
}
