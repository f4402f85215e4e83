//! One simulator step (policy decision + environment step) on the paper scenario and the city.
//! Run: `make bench` (or `cargo bench --bench sim_step`); results in docs/BENCHMARKS.md.

use agdrp::cli::load_scenario;
use agdrp::policy::{analytic, Action, Policy};
use agdrp::sim::{Environment, Scenario};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;

fn bench_scenario(c: &mut Criterion, name: &str, router: &str, scheduler: &str) {
    let scenario = load_scenario(name).expect("built-in scenario");
    bench_step(c, &format!("sim_step/{name}"), scenario, router, scheduler);
}

fn bench_step(c: &mut Criterion, group: &str, scenario: Scenario, router: &str, scheduler: &str) {
    let params = scenario.policy.router_params();
    let seed = scenario.seed;
    let mut env = Environment::new(scenario).expect("environment");
    let mut policy = analytic(router, scheduler, env.network(), params, seed).expect("policy");
    let mut action = Action::default();
    let mut group = c.benchmark_group(group);
    group.throughput(Throughput::Elements(1));
    group.bench_function(format!("{router}+{scheduler}"), |b| {
        b.iter(|| {
            if env.is_done() {
                env.reset(seed);
                policy.reset(seed);
            }
            policy
                .act_into(&env.observation(), &mut action)
                .expect("act");
            black_box(env.step(&action).expect("step").reward)
        })
    });
    group.finish();
}

fn steps(c: &mut Criterion) {
    bench_scenario(c, "paper", "travel-time", "round-robin");
    bench_scenario(c, "paper", "aoi-aware", "round-robin");
    bench_scenario(c, "city-20x20", "travel-time", "round-robin");
}

/// Cost per step against fleet size on the 20x20 city (N = V/4, as in the paper).
fn scaling(c: &mut Criterion) {
    for vehicles in [1_000, 2_500, 5_000, 10_000] {
        let mut s = load_scenario("city-20x20").expect("built-in scenario");
        s.fleet.vehicles = vehicles;
        s.radio.rbs = vehicles / 4;
        bench_step(
            c,
            &format!("sim_step_scaling/city-20x20/{vehicles}"),
            s,
            "travel-time",
            "round-robin",
        );
    }
}

criterion_group!(benches, steps, scaling);
criterion_main!(benches);
