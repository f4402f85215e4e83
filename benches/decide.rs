//! One per-vehicle decision of a learned policy on CPU: the CV's features, the actor on that
//! one row, and the residual next-hop decoding (its base router's Dijkstra begun afresh, as
//! for the first CV bound for a destination in a slot). The shipped `paper` policy acts on
//! the `paper` scenario 50 slots in; the actor alone on one row and on a batch of 40, through
//! the plain-Rust actor (what a policy file on CPU uses) and through libtorch. Run:
//! `cargo bench --bench decide`; results in docs/BENCHMARKS.md (the target: ≤ 50 µs).

use agdrp::agent::learned::{encoder_for, LearnedPolicy};
use agdrp::cli::load_scenario;
use agdrp::model::bs::Position;
use agdrp::model::ids::VehicleId;
use agdrp::policy::decode::SlotDecoder;
use agdrp::policy::encoding::{active_rows, PER_VEHICLE_OBS_DIM};
use agdrp::policy::{analytic, Action, Policy};
use agdrp::sim::Environment;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

const POLICY: &str = "policies/sac-agdrp-per-vehicle-paper.safetensors";

fn decide(c: &mut Criterion) {
    tch::set_num_threads(1);
    let scenario = load_scenario("paper").expect("built-in scenario");
    let slot_s = scenario.slot_s();
    let mut env = Environment::new(scenario.clone()).expect("environment");
    let params = scenario.policy.router_params();
    let mut warm =
        analytic("travel-time", "round-robin", env.network(), params, 1).expect("router");
    let mut action = Action::default();
    for _ in 0..50 {
        warm.act_into(&env.observation(), &mut action).expect("act");
        env.step(&action).expect("step");
    }
    let policy = LearnedPolicy::load(
        Path::new(POLICY),
        &scenario,
        env.network(),
        tch::Device::Cpu,
    )
    .expect("the shipped paper policy");
    let obs = env.observation();
    let net = obs.network;
    let mut encoder = encoder_for(&scenario, net);
    encoder.refresh(&obs);
    let (v, veh) = obs
        .bs
        .vehicles()
        .iter()
        .enumerate()
        .find(|(_, b)| b.active)
        .expect("an active CV 50 slots in");
    let v = VehicleId::from_index(v);
    let at = match veh.reported {
        Position::At(m) => m,
        Position::On { link, .. } => net.link(link).to,
    };
    let mut libtorch = LearnedPolicy::load(
        Path::new(POLICY),
        &scenario,
        env.network(),
        tch::Device::Cpu,
    )
    .expect("the shipped paper policy");
    libtorch.use_libtorch();
    let mut decoder = SlotDecoder::default();
    let (route, guard) = (policy.route_decoding(), policy.route_guard());
    let mut x = [0f32; PER_VEHICLE_OBS_DIM];
    encoder.per_vehicle(&obs, v, Some(at), &mut x);
    // The server batches concurrent next hops and the simulator all of a slot's CVs: the
    // cost per decision of a batch of 40, the rows this slot gives the actor (its active
    // CVs, waiting or on a link), repeated up to 40.
    let (cvs, waiting) = active_rows(&obs);
    let mut rows = vec![0f32; 40 * PER_VEHICLE_OBS_DIM];
    for (r, row) in rows.chunks_exact_mut(PER_VEHICLE_OBS_DIM).enumerate() {
        let i = r % cvs.len();
        encoder.per_vehicle(&obs, cvs[i], waiting[i], row);
    }
    if let Some(z) = policy.relu_zero_fractions(&rows, 40) {
        eprintln!("hidden layers' ReLU zeros on the 40 rows: {z:.3?}");
    }
    let mut g = c.benchmark_group("policy");
    g.bench_function("sac-per-vehicle/forward/1cv", |b| {
        b.iter(|| black_box(policy.forward(&x, 1).expect("forward")))
    });
    g.bench_function("sac-per-vehicle/forward/40cvs", |b| {
        b.iter(|| black_box(policy.forward(&rows, 40).expect("forward")))
    });
    g.bench_function("sac-per-vehicle/forward-libtorch/1cv", |b| {
        b.iter(|| black_box(libtorch.forward(&x, 1).expect("forward")))
    });
    g.bench_function("sac-per-vehicle/forward-libtorch/40cvs", |b| {
        b.iter(|| black_box(libtorch.forward(&rows, 40).expect("forward")))
    });
    g.bench_function("sac-per-vehicle/decide/1cv", |b| {
        b.iter(|| {
            encoder.per_vehicle(&obs, v, Some(at), &mut x);
            let y = policy.forward(&x, 1).expect("forward");
            decoder.begin_slot(net, encoder.estimates(), slot_s);
            let prepared = decoder.prepare(
                net,
                route,
                at,
                None,
                veh.destination,
                agdrp::policy::slots::SlotLayout::Compass,
            );
            black_box(prepared.pick(net, &y[..4], guard))
        })
    });
    g.finish();
}

criterion_group!(benches, decide);
criterion_main!(benches);
