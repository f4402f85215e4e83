//! One gradient update of DDPG and SAC at Table I sizes (batch 32), SAC's with a route critic
//! too, and one per-vehicle act for 40 CVs. Run: `cargo bench --bench agent_update`; results
//! in docs/BENCHMARKS.md.

use agdrp::agent::torch::build_agent;
use agdrp::agent::{AgentConfig, Algo, Batch, RouteCritic};
use agdrp::model::rng::Rng;
use agdrp::policy::encoding::{PER_VEHICLE_ACT_DIM as A, PER_VEHICLE_OBS_DIM as O};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn batch(n: usize, rng: &mut Rng) -> Batch {
    let mut v = |k: usize| {
        (0..k)
            .map(|_| rng.uniform(-1.0, 1.0) as f32)
            .collect::<Vec<_>>()
    };
    Batch {
        n,
        obs: v(n * O),
        act: v(n * A),
        rew: v(n),
        next_obs: v(n * O),
        done: vec![0.0; n],
        rew_route: v(n),
    }
}

fn updates(c: &mut Criterion) {
    tch::set_num_threads(1);
    let mut g = c.benchmark_group("agent");
    g.sample_size(20);
    for algo in [Algo::Ddpg, Algo::Sac] {
        let cfg = AgentConfig {
            algo,
            ..AgentConfig::default()
        };
        let mut agent = build_agent(&cfg, O, A, tch::Device::Cpu).expect("agent");
        let mut rng = Rng::new(1, 1);
        let b = batch(32, &mut rng);
        g.bench_function(format!("{algo}/update/batch32"), |bch| {
            bch.iter(|| black_box(agent.update(&b, &mut rng)))
        });
        let obs = batch(40, &mut rng).obs;
        g.bench_function(format!("{algo}/act/40cvs"), |bch| {
            bch.iter(|| black_box(agent.act(&obs, 40, true, &mut rng)))
        });
    }
    // A critic per head (`--route-critic`): a second critic pair and value network.
    let cfg = AgentConfig {
        route_critic: Some(RouteCritic::per_vehicle_directions()),
        ..AgentConfig::default()
    };
    let mut agent = build_agent(&cfg, O, A, tch::Device::Cpu).expect("agent");
    let mut rng = Rng::new(1, 1);
    let b = batch(32, &mut rng);
    g.bench_function("sac-route-critic/update/batch32", |bch| {
        bch.iter(|| black_box(agent.update(&b, &mut rng)))
    });
    g.finish();
}

criterion_group!(benches, updates);
criterion_main!(benches);
