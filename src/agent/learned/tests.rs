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
    fresh_file_with(algo, encoding, RouteDecoding::Argmax)
}

/// [`fresh_file`] with `route` as its next-hop decoding.
fn fresh_file_with(
    algo: Algo,
    encoding: EncodingKind,
    route: RouteDecoding,
) -> (PolicyFile, Scenario) {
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
        route_decoding: route,
        route_guard: RouteGuard::None,
        select: None,
    };
    let env = Environment::new(scenario.clone()).expect("environment");
    let (od, ad) = encoding.dims(&env);
    let agent = build_agent(&cfg.agent_for(env.network()), od, ad, Device::Cpu).expect("agent");
    let t = Trainer::new(cfg, agent).expect("trainer");
    (policy_file(&t), scenario)
}

#[test]
fn on_cpu_a_policy_file_runs_natively_and_agrees_with_libtorch_to_rounding() {
    for algo in [Algo::Sac, Algo::Ddpg] {
        for encoding in [
            EncodingKind::PerVehicle,
            EncodingKind::PerLink,
            EncodingKind::Central,
        ] {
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

/// A wheel: a hub joined to six rim intersections 60° apart, the rim a ring — six roads
/// leave the hub, so there is no compass table — with a scenario of 12 CVs on it.
fn wheel_scenario(dir: &Path) -> Scenario {
    let mut nodes = vec![r#"{"id": "hub", "x_m": 0, "y_m": 0}"#.to_owned()];
    let mut roads = Vec::new();
    for k in 0..6 {
        let a = (k as f64 * 60.0 + 10.0).to_radians();
        nodes.push(format!(
            r#"{{"id": "rim{k}", "x_m": {:.1}, "y_m": {:.1}}}"#,
            400.0 * a.sin(),
            400.0 * a.cos()
        ));
        roads.push(format!(
            r#"{{"id": "spoke{k}", "from": "hub", "to": "rim{k}", "length_m": 400}}"#
        ));
        roads.push(format!(
            r#"{{"id": "ring{k}", "from": "rim{k}", "to": "rim{}", "length_m": 400}}"#,
            (k + 1) % 6
        ));
    }
    let json = format!(
        r#"{{"intersections": [{}], "roads": [{}]}}"#,
        nodes.join(", "),
        roads.join(", ")
    );
    std::fs::write(dir.join("wheel.json"), json).expect("network file");
    let toml = "name = \"wheel\"\n[network]\nfile = \"wheel.json\"\n[fleet]\nvehicles = 12\n[radio]\nrbs = 3\n";
    Scenario::from_toml(toml, dir).expect("wheel scenario")
}

#[test]
fn a_per_link_policy_trained_on_a_grid_acts_on_a_junction_of_six_roads() {
    let dir = tempfile::tempdir().expect("temp dir");
    let wheel = wheel_scenario(dir.path());
    let mut env = Environment::new(wheel.clone()).expect("environment");
    assert!(env.network().compass().is_err(), "no compass table");
    for algo in [Algo::Sac, Algo::Ddpg] {
        let (file, _) = fresh_file_with(algo, EncodingKind::PerLink, RouteDecoding::Residual);
        let load = || {
            LearnedPolicy::from_file(&file, Path::new("t"), &wheel, env.network(), Device::Cpu)
                .expect("a per-link file loads on any network")
        };
        let native = load();
        let mut torch = load();
        torch.use_libtorch();
        assert_eq!(native.layout(), SlotLayout::Links { width: 6 });
        assert_eq!((native.obs_dim(), native.act_dim()), (6 + 6 * 6, 7));
        let n = 9;
        let mut rng = Rng::new(5, 0);
        let x: Vec<f32> = (0..n * native.obs_dim())
            .map(|_| rng.uniform(-2.0, 2.0) as f32)
            .collect();
        let (a, b) = (
            native.forward(&x, n).unwrap(),
            torch.forward(&x, n).unwrap(),
        );
        let worst = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        assert!(worst <= 1e-5, "{algo:?}: max |native − libtorch| = {worst}");
        // With the downhill guard every hop nears the destination: all CVs arrive.
        let mut p = load();
        p.set_route_guard(RouteGuard::Downhill)
            .expect("a residual decoding");
        let m = run_episode(&mut env, &mut p, 7).expect("runs").metrics;
        assert_eq!(m.arrived, 12, "{algo:?}: {m:?}");
    }
    // The per-vehicle encoding is refused there, naming the junction.
    let (file, _) = fresh_file(Algo::Sac, EncodingKind::PerVehicle);
    let err = LearnedPolicy::from_file(&file, Path::new("t"), &wheel, env.network(), Device::Cpu)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("hub"), "{err}");
}
