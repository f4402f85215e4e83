//! Unit tests of SAC: its targets, learning on bandits, the route critic and exact resume.

use super::super::test_util::{
    bandit_batch, check_actor_load, check_exact_resume, check_load_errors, random_batch, tiny,
};
use super::*;
use crate::agent::RouteCritic;

/// `cfg` with the learning rates and sizes the bandit tests learn with.
fn bandit_cfg(cfg: AgentConfig) -> AgentConfig {
    AgentConfig {
        actor_lr: 1e-3,
        critic_lr: 3e-3,
        value_lr: 3e-3,
        alpha_lr: 3e-3,
        sac_actor_hidden: vec![32, 32],
        sac_critic_hidden: vec![32, 32],
        ..cfg
    }
}

fn variants() -> [AgentConfig; 2] {
    [
        tiny(Algo::Sac),
        AgentConfig {
            sac_value_network: false,
            ..tiny(Algo::Sac)
        },
    ]
}

fn t(xs: &[f32]) -> Tensor {
    Tensor::from_slice(xs)
}

#[test]
fn the_actor_alone_loads_from_another_agents_actor_state() {
    check_actor_load(
        |seed| {
            Sac::new(
                &AgentConfig {
                    seed,
                    ..tiny(Algo::Sac)
                },
                3,
                2,
                Device::Cpu,
            )
            .unwrap()
        },
        |a, arrays| a.load_actor_state(arrays),
    );
}

#[test]
fn the_critic_targets_use_the_smaller_critic_and_the_entropy_bonus() {
    let (q1, q2, logp) = (
        t(&[1.0, 5.0, -2.0]),
        t(&[3.0, 4.0, -1.0]),
        t(&[-1.0, 0.5, 2.0]),
    );
    let v = tensor_to_vec(&soft_value_target(&q1, &q2, &logp, 0.2));
    let want = [1.0 + 0.2, 4.0 - 0.1, -2.0 - 0.4];
    assert!(
        v.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6),
        "{v:?}"
    );
    let (r, done) = (t(&[0.5, 0.5, -1.0]), t(&[0.0, 1.0, 0.0]));
    let y = tensor_to_vec(&soft_q_target(&r, &done, &q1, &q2, &logp, 0.2, 0.9));
    assert!((y[0] - (0.5 + 0.9 * 1.2)).abs() < 1e-6);
    assert_eq!(y[1], 0.5, "done: exactly the reward");
    assert!((y[2] - (-1.0 + 0.9 * -2.4)).abs() < 1e-6);
}

#[test]
fn with_done_the_sac_critic_target_is_the_reward_in_both_variants() {
    for cfg in variants() {
        let a = Sac::new(&cfg, 3, 2, Device::Cpu).unwrap();
        let mut rng = Rng::new(3, 0);
        let batch = random_batch(&mut rng, 6, 3, 2, 1.0);
        let y = tensor_to_vec(
            &a.critic_targets_of(
                &BatchTensors::new(&batch, 3, 2, None, Device::Cpu),
                0.2,
                &mut rng,
            )
            .0,
        );
        assert_eq!(y, batch.rew);
    }
}

#[test]
fn sac_learns_a_one_step_bandit_in_both_variants() {
    for cfg in variants() {
        let cfg = bandit_cfg(cfg);
        let mut a = Sac::new(&cfg, 2, 1, Device::Cpu).unwrap();
        let mut rng = Rng::new(1, 0);
        for _ in 0..2000 {
            let b = bandit_batch(&mut rng, 64);
            a.update(&b, &mut rng);
        }
        let obs: Vec<f32> = (0..20).map(|_| rng.normal() as f32).collect();
        let act = a.act(&obs, 10, false, &mut rng);
        assert!(
            act.iter().all(|x| (x - 0.5).abs() < 0.15),
            "value network {}: {act:?}",
            cfg.sac_value_network
        );
        let explore = a.act(&obs, 10, true, &mut rng);
        assert!(explore.iter().all(|x| (-1.0..=1.0).contains(x)));
        assert!(
            a.alpha() < cfg.init_alpha,
            "the temperature fell: {}",
            a.alpha()
        );
    }
}

/// A one-step bandit on two components whose reward wants a = (−0.5, 0.5) and whose route
/// reward wants a₀ = +0.5: terminal, uniformly random logged actions.
fn two_reward_bandit(rng: &mut Rng, n: usize) -> Batch {
    let obs: Vec<f32> = (0..2 * n).map(|_| rng.normal() as f32).collect();
    let act: Vec<f32> = (0..2 * n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
    let sq = |x: f32| x * x;
    let (rew, rew_route) = act
        .chunks(2)
        .map(|a| {
            (
                -sq(a[0] + 0.5) - sq(a[1] - 0.5),
                -sq(a[0] - 0.5) - sq(a[1] + 0.9),
            )
        })
        .unzip();
    Batch {
        n,
        next_obs: obs.clone(),
        obs,
        act,
        rew,
        rew_route,
        done: vec![1.0; n],
    }
}

#[test]
fn a_route_critic_trains_its_components_on_the_route_reward_and_the_rest_on_the_reward() {
    // Without a route critic only with the value network: the value-free SAC's single
    // pair is the one `sac_learns_a_one_step_bandit_in_both_variants` checks.
    for (value_network, route) in [(true, false), (true, true), (false, true)] {
        let cfg = bandit_cfg(AgentConfig {
            sac_value_network: value_network,
            route_critic: route.then(|| RouteCritic {
                components: vec![0],
            }),
            ..tiny(Algo::Sac)
        });
        let mut a = Sac::new(&cfg, 2, 2, Device::Cpu).unwrap();
        let mut rng = Rng::new(1, 0);
        for _ in 0..1500 {
            let b = two_reward_bandit(&mut rng, 64);
            a.update(&b, &mut rng);
        }
        let obs: Vec<f32> = (0..20).map(|_| rng.normal() as f32).collect();
        let act = a.act(&obs, 10, false, &mut rng);
        // Component 0 follows the route reward with a route critic, the reward
        // without; component 1 follows the reward either way.
        let want = [if route { 0.5 } else { -0.5 }, 0.5];
        assert!(
            act.chunks(2)
                .all(|x| (x[0] - want[0]).abs() < 0.15 && (x[1] - want[1]).abs() < 0.15),
            "value network {value_network}, route critic {route}: {act:?}"
        );
    }
}

#[test]
#[should_panic(expected = "needs the batch's route reward")]
fn a_route_critic_refuses_a_batch_without_the_route_reward() {
    let cfg = AgentConfig {
        route_critic: Some(RouteCritic {
            components: vec![0],
        }),
        ..tiny(Algo::Sac)
    };
    let mut a = Sac::new(&cfg, 3, 2, Device::Cpu).unwrap();
    let mut rng = Rng::new(2, 0);
    let mut b = random_batch(&mut rng, 4, 3, 2, 0.0);
    b.rew_route.clear();
    a.update(&b, &mut rng);
}

#[test]
fn the_target_networks_move_toward_the_online_ones_by_tau() {
    for (cfg, pairs) in variants().into_iter().zip([
        [("value", "value_target"); 2],
        [("critic1", "critic1_target"), ("critic2", "critic2_target")],
    ]) {
        let mut a = Sac::new(&cfg, 3, 2, Device::Cpu).unwrap();
        let get = |s: &[NamedArray], n: &str| s.iter().find(|x| x.name == n).unwrap().data.clone();
        let before = a.state();
        let mut rng = Rng::new(4, 0);
        a.update(&random_batch(&mut rng, 16, 3, 2, 0.0), &mut rng);
        let after = a.state();
        let tau = cfg.tau as f32;
        for (online, target) in pairs {
            for var in ["l0.weight", "l2.bias"] {
                let (o0, t0) = (
                    get(&before, &format!("{online}.{var}")),
                    get(&before, &format!("{target}.{var}")),
                );
                assert_eq!(o0, t0, "{target} starts as a copy");
                let (o1, t1) = (
                    get(&after, &format!("{online}.{var}")),
                    get(&after, &format!("{target}.{var}")),
                );
                assert_ne!(o1, o0);
                assert!(t1
                    .iter()
                    .zip(&o1)
                    .zip(&t0)
                    .all(|((t1, o1), t0)| (t1 - (tau * o1 + (1.0 - tau) * t0)).abs() < 1e-6));
            }
        }
    }
}

#[test]
fn sac_resumes_exactly_from_its_state_in_every_variant() {
    for cfg in variants() {
        check_exact_resume(&cfg);
        check_exact_resume(&AgentConfig {
            route_critic: Some(RouteCritic {
                components: vec![1],
            }),
            ..cfg
        });
    }
    check_exact_resume(&AgentConfig {
        auto_entropy: false,
        grad_clip_norm: Some(0.5),
        ..tiny(Algo::Sac)
    });
}

#[test]
fn sac_refuses_a_mismatched_state_and_names_its_tensors_stably() {
    for cfg in variants() {
        check_load_errors(&cfg);
    }
    let names = |cfg: &AgentConfig| -> Vec<String> {
        Sac::new(cfg, 3, 2, Device::Cpu)
            .unwrap()
            .state()
            .into_iter()
            .map(|x| x.name)
            .collect()
    };
    let v1 = names(&tiny(Algo::Sac));
    for n in [
        "actor.trunk.l0.weight",
        "actor.log_std.bias",
        "critic2.l2.weight",
        "value_target.l1.bias",
        "log_alpha",
        "adam.alpha.m.log_alpha",
        "adam.value.step",
        "adam.critic1.v.l0.weight",
    ] {
        assert!(v1.contains(&n.to_string()), "{n} in {v1:?}");
    }
    let v2 = names(&AgentConfig {
        sac_value_network: false,
        auto_entropy: false,
        ..tiny(Algo::Sac)
    });
    assert!(v2.contains(&"critic1_target.l0.weight".to_string()));
    assert!(
        !v2.iter()
            .any(|n| n.contains("value") || n.contains("alpha")),
        "{v2:?}"
    );
    // A value-network checkpoint does not load into a value-free agent.
    let mut a = Sac::new(
        &AgentConfig {
            sac_value_network: false,
            ..tiny(Algo::Sac)
        },
        3,
        2,
        Device::Cpu,
    )
    .unwrap();
    let s = Sac::new(&tiny(Algo::Sac), 3, 2, Device::Cpu)
        .unwrap()
        .state();
    assert!(
        matches!(a.load_state(&s), Err(AgentError::MissingTensor(n)) if n.starts_with("critic1_target"))
    );
    // The route pair's names carry `route.`, and a checkpoint without them does not load.
    for value_network in [true, false] {
        let cfg = AgentConfig {
            sac_value_network: value_network,
            route_critic: Some(RouteCritic {
                components: vec![0],
            }),
            ..tiny(Algo::Sac)
        };
        let v3 = names(&cfg);
        let plain = names(&AgentConfig {
            route_critic: None,
            ..cfg.clone()
        });
        let (route, main): (Vec<&String>, Vec<&String>) = v3
            .iter()
            .partition(|n| n.starts_with("route.") || n.starts_with("adam.route."));
        assert_eq!(
            main,
            plain.iter().collect::<Vec<_>>(),
            "the main pair's names"
        );
        let want = if value_network {
            ["route.value_target.l0.weight", "adam.route.value.step"]
        } else {
            ["route.critic2_target.l0.weight", "adam.route.critic2.step"]
        };
        for n in ["route.critic1.l0.weight", want[0], want[1]] {
            assert!(v3.contains(&n.to_string()), "{n} in {route:?}");
        }
        let mut a = Sac::new(&cfg, 3, 2, Device::Cpu).unwrap();
        let s = Sac::new(
            &AgentConfig {
                route_critic: None,
                ..cfg.clone()
            },
            3,
            2,
            Device::Cpu,
        )
        .unwrap()
        .state();
        assert!(
            matches!(a.load_state(&s), Err(AgentError::MissingTensor(n)) if n.starts_with("route."))
        );
    }
}

#[test]
fn without_auto_entropy_the_temperature_stays_fixed() {
    let cfg = AgentConfig {
        auto_entropy: false,
        init_alpha: 0.05,
        ..tiny(Algo::Sac)
    };
    let mut a = Sac::new(&cfg, 3, 2, Device::Cpu).unwrap();
    let mut rng = Rng::new(5, 0);
    for _ in 0..3 {
        let s = a.update(&random_batch(&mut rng, 8, 3, 2, 0.0), &mut rng);
        assert!((s.alpha - 0.05).abs() < 1e-7);
    }
}

/// `cargo test --release --lib sac_update_timing -- --ignored --nocapture`
#[test]
#[ignore = "timing, not a check"]
fn sac_update_timing_with_table_i_sizes() {
    for (od, ad) in [(30, 5), (464, 560)] {
        for value in [true, false] {
            let cfg = AgentConfig {
                sac_value_network: value,
                ..AgentConfig::table_i(Algo::Sac)
            };
            let mut a = Sac::new(&cfg, od, ad, Device::Cpu).unwrap();
            let mut rng = Rng::new(6, 0);
            let batches: Vec<Batch> = (0..30)
                .map(|_| random_batch(&mut rng, cfg.batch_size, od, ad, 0.0))
                .collect();
            for b in &batches[..5] {
                a.update(b, &mut rng);
            }
            let mut ms: Vec<f64> = batches[5..]
                .iter()
                .map(|b| {
                    let start = std::time::Instant::now();
                    a.update(b, &mut rng);
                    start.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            ms.sort_by(f64::total_cmp);
            println!(
                "SAC (value net {value}) obs {od} act {ad} batch {}: median {:.2} ms, min {:.2} ms per update on {} threads",
                cfg.batch_size,
                ms[ms.len() / 2],
                ms[0],
                tch::get_num_threads()
            );
        }
    }
}
