//! Simulator invariants on real scenarios: determinism, conservation, the AoI bound, and
//! refusal of invalid actions.

use agdrp::cli::load_scenario;
use agdrp::model::{Grant, IntersectionId, Position, RbId, VehicleId};
use agdrp::policy::{analytic, Action, NextHop, Policy, ROUTERS, SCHEDULERS};
use agdrp::sim::{run_episode, ActionError, Environment, Scenario};
use proptest::prelude::*;

fn env(name: &str) -> Environment {
    Environment::new(load_scenario(name).unwrap()).unwrap()
}

fn policy(env: &Environment, router: &str, scheduler: &str, seed: u64) -> Box<dyn Policy> {
    let p = env.scenario().policy.router_params();
    Box::new(analytic(router, scheduler, env.network(), p, seed).unwrap())
}

/// Runs an episode and records every CV's true position at every slot.
fn trajectory(
    env: &mut Environment,
    router: &str,
    scheduler: &str,
    seed: u64,
) -> Vec<Vec<(Position, bool)>> {
    let mut p = policy(env, router, scheduler, seed);
    env.set_expose_truth(p.needs_truth());
    env.reset(seed);
    p.reset(seed);
    let mut out = Vec::new();
    let mut a = Action::default();
    while !env.is_done() {
        p.act_into(&env.observation(), &mut a).unwrap();
        env.step(&a).unwrap();
        out.push(
            env.true_positions()
                .map(|(_, pos, act)| (pos, act))
                .collect(),
        );
    }
    out
}

#[test]
fn the_same_seed_gives_the_same_trajectory_and_another_seed_does_not() {
    for scheduler in SCHEDULERS {
        let mut e = env("tiny");
        let a = trajectory(&mut e, "aoi-aware", scheduler, 3);
        let b = trajectory(&mut e, "aoi-aware", scheduler, 3);
        assert_eq!(a, b, "{scheduler}");
        let c = trajectory(&mut e, "aoi-aware", scheduler, 4);
        assert_ne!(a, c, "{scheduler}");
    }
    let mut e = env("paper");
    let mut p1 = policy(&e, "travel-time", "random", 9);
    let s1 = run_episode(&mut e, p1.as_mut(), 9).unwrap();
    let mut p2 = policy(&e, "travel-time", "random", 9);
    let s2 = run_episode(&mut e, p2.as_mut(), 9).unwrap();
    assert_eq!(s1.metrics, s2.metrics);
}

#[test]
fn every_policy_brings_every_paper_vehicle_home() {
    let mut e = env("paper");
    for router in ROUTERS {
        for scheduler in SCHEDULERS {
            let mut p = policy(&e, router, scheduler, 1);
            let s = run_episode(&mut e, p.as_mut(), 1).unwrap();
            assert_eq!(s.metrics.arrived, 40, "{router}+{scheduler}");
            assert!(s.metrics.mean_vehicle_travel_time_s > 0.0);
            assert!(
                s.metrics.mean_road_travel_time_s >= 17.9,
                "{router}: {}",
                s.metrics.mean_road_travel_time_s
            );
        }
    }
}

#[test]
fn round_robin_and_max_age_first_hold_mean_aoi_at_the_bound_while_the_fleet_is_constant() {
    for scheduler in ["round-robin", "max-age-first"] {
        let mut e = env("paper");
        e.set_trace(true);
        let mut p = policy(&e, "travel-time", scheduler, 1);
        run_episode(&mut e, p.as_mut(), 1).unwrap();
        let bound = e.scenario().aoi_bound_slots();
        let trace = e.trace().unwrap();
        let first_arrival = trace.iter().position(|r| r.arrived > 0).unwrap();
        assert!(first_arrival > 100, "{first_arrival}");
        // The initial AoI (5 slots) drains after one round-robin cycle of V/N = 4 slots.
        for r in &trace[4..first_arrival] {
            assert!(
                (r.mean_aoi_slots - bound).abs() < 1e-9,
                "{scheduler} slot {}: {}",
                r.slot,
                r.mean_aoi_slots
            );
        }
    }
    let mut e = env("paper");
    e.set_trace(true);
    let mut p = policy(&e, "travel-time", "random", 1);
    run_episode(&mut e, p.as_mut(), 1).unwrap();
    let t = e.trace().unwrap();
    let mean = t[10..200].iter().map(|r| r.mean_aoi_slots).sum::<f64>() / 190.0;
    assert!(
        mean > 2.0,
        "random scheduling stays above the bound: {mean}"
    );
}

#[test]
fn an_invalid_action_is_refused_and_changes_nothing() {
    let mut e = env("tiny");
    let obs = e.observation();
    let d = obs.decisions[0];
    let far = (0..6)
        .map(IntersectionId)
        .find(|&m| m != d.at && e.network().link_between(d.at, m).is_none())
        .unwrap();
    let before: Vec<_> = e.true_positions().collect();
    let slot = e.slot();
    let g = |v, n| Grant {
        vehicle: VehicleId(v),
        rb: RbId(n),
    };
    let bad = [
        (
            Action {
                next_hops: vec![NextHop {
                    vehicle: d.vehicle,
                    next: far,
                }],
                grants: vec![],
            },
            ActionError::NotAdjacent {
                vehicle: d.vehicle,
                at: d.at,
                next: far,
            },
        ),
        (
            Action {
                next_hops: vec![],
                grants: vec![g(0, 0), g(1, 0)],
            },
            ActionError::Grant(agdrp::model::GrantError::RbTwice(RbId(0))),
        ),
        (
            Action {
                next_hops: vec![],
                grants: vec![g(0, 0), g(0, 1)],
            },
            ActionError::Grant(agdrp::model::GrantError::VehicleTwice(VehicleId(0))),
        ),
        (
            Action {
                next_hops: vec![],
                grants: vec![g(0, 7)],
            },
            ActionError::Grant(agdrp::model::GrantError::UnknownRb {
                rb: RbId(7),
                rbs: 2,
            }),
        ),
    ];
    for (a, want) in bad {
        let got = e.step(&a).err().unwrap();
        assert_eq!(got, want);
        assert!(!got.to_string().is_empty());
        assert_eq!(e.slot(), slot);
        assert_eq!(e.true_positions().collect::<Vec<_>>(), before);
    }
    // A CV already on a link cannot take a next hop.
    let next = e.network().link(e.network().outgoing(d.at)[0]).to;
    let go = Action {
        next_hops: vec![NextHop {
            vehicle: d.vehicle,
            next,
        }],
        grants: vec![],
    };
    e.step(&go).unwrap();
    assert_eq!(
        e.step(&go).err().unwrap(),
        ActionError::NotWaiting(d.vehicle)
    );
    let twice = Action {
        next_hops: vec![
            NextHop {
                vehicle: VehicleId(1),
                next: e
                    .network()
                    .link(
                        e.network().outgoing(
                            e.observation()
                                .decisions
                                .iter()
                                .find(|x| x.vehicle == VehicleId(1))
                                .unwrap()
                                .at
                        )[0]
                    )
                    .to
            };
            2
        ],
        grants: vec![],
    };
    assert_eq!(
        e.step(&twice).err().unwrap(),
        ActionError::DuplicateHop(VehicleId(1))
    );
}

#[test]
fn a_waiting_vehicle_without_a_next_hop_waits_and_stays_in_the_decision_list() {
    let mut e = env("tiny");
    let n = e.observation().decisions.len();
    e.step(&Action::default()).unwrap();
    assert_eq!(e.observation().decisions.len(), n);
    assert!(e
        .true_positions()
        .all(|(_, p, _)| matches!(p, Position::At(_))));
}

#[test]
fn the_bs_sees_only_reported_positions() {
    let mut e = env("paper");
    let mut p = policy(&e, "travel-time", "round-robin", 1);
    let mut a = Action::default();
    for _ in 0..50 {
        p.act_into(&e.observation(), &mut a).unwrap();
        e.step(&a).unwrap();
    }
    // Stop granting: true positions move on, the BS's picture freezes.
    let frozen: Vec<_> = e.bs().vehicles().iter().map(|v| v.reported).collect();
    for _ in 0..50 {
        p.act_into(&e.observation(), &mut a).unwrap();
        a.grants.clear();
        e.step(&a).unwrap();
    }
    let now: Vec<_> = e.bs().vehicles().iter().map(|v| v.reported).collect();
    assert_eq!(frozen, now);
    let moved = e
        .true_positions()
        .zip(&now)
        .filter(|((_, t, _), r)| t != *r)
        .count();
    assert!(moved > 30, "{moved}");
    assert!(e.bs().mean_aoi_slots() >= 50.0);
}

fn random_scenario(
    rows: usize,
    cols: usize,
    vehicles: usize,
    rbs: usize,
    cap: f64,
    seed: u64,
) -> Scenario {
    let text = format!(
        "name = \"prop\"\nseed = {seed}\nmax_steps = 3000\n[network]\nrows = {rows}\ncols = {cols}\ncapacity = {cap}\n\
         [fleet]\nvehicles = {vehicles}\n[radio]\nrbs = {rbs}\n"
    );
    Scenario::from_toml(&text, std::path::Path::new(".")).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn vehicles_are_conserved_and_never_leave_their_links(
        rows in 1usize..4, cols in 2usize..4, vehicles in 1usize..30, rbs in 1usize..8,
        cap in 0.5f64..6.0, seed in any::<u64>(), r in 0usize..4, s in 0usize..3,
    ) {
        let mut e = Environment::new(random_scenario(rows, cols, vehicles, rbs, cap, seed)).unwrap();
        let mut p = policy(&e, ROUTERS[r], SCHEDULERS[s], seed);
        e.set_expose_truth(p.needs_truth());
        let mut a = Action::default();
        let net = e.network().clone();
        let mut arrived_prev = 0;
        while !e.is_done() {
            p.act_into(&e.observation(), &mut a).unwrap();
            e.step(&a).unwrap();
            let mut flows = vec![0u32; net.num_links()];
            let mut active = 0;
            for (_, pos, act) in e.true_positions() {
                if let Position::On { link, offset_m } = pos {
                    prop_assert!(act);
                    prop_assert!(offset_m >= 0.0 && offset_m < net.link(link).length_m);
                    flows[link.index()] += 1;
                }
                active += act as usize;
            }
            prop_assert_eq!(&flows[..], e.true_flows());
            prop_assert_eq!(active, e.bs().active_count());
            let arrived = vehicles - active;
            prop_assert!(arrived >= arrived_prev);
            arrived_prev = arrived;
        }
        prop_assert_eq!(e.metrics().arrived, arrived_prev);
    }
}

#[test]
fn the_paper_code_estimator_runs_every_router_and_changes_the_estimates() {
    let text = "name = \"pc\"\n[traffic]\nestimator = \"paper-code\"\n";
    let s = Scenario::from_toml(text, std::path::Path::new(".")).unwrap();
    let mut e = Environment::new(s).unwrap();
    for router in ROUTERS {
        let mut p = policy(&e, router, "round-robin", 2);
        let r = run_episode(&mut e, p.as_mut(), 2).unwrap();
        assert_eq!(r.metrics.arrived, 40, "{router}");
    }
    // With CVs placed on a link, paper-code's est_cap = C − F̂ − ΔM·⌊…⌋ is below C.
    let mut p = policy(&e, "travel-time", "round-robin", 2);
    e.reset(2);
    let mut a = Action::default();
    for _ in 0..20 {
        p.act_into(&e.observation(), &mut a).unwrap();
        e.step(&a).unwrap();
    }
    let net = e.network().clone();
    let busy = (0..net.num_links())
        .map(agdrp::model::LinkId::from_index)
        .find(|&l| e.bs().flow(l) > 0)
        .unwrap();
    let est = e.bs().estimate(&net, busy);
    assert_eq!(
        est.capacity,
        net.link(busy).capacity - e.bs().flow(busy) as f64
    );
}

#[test]
fn a_banned_turn_is_refused_and_every_router_brings_the_fleet_home_around_it() {
    // A — B — C and a detour B — D — C; from A at B straight on to C is banned.
    let dir = tempfile::tempdir().unwrap();
    let net = dir.path().join("net.json");
    std::fs::write(
        &net,
        r#"{"intersections": [{"id": "A", "x_m": 0, "y_m": 0}, {"id": "B", "x_m": 200, "y_m": 0},
             {"id": "C", "x_m": 400, "y_m": 0}, {"id": "D", "x_m": 300, "y_m": 150}],
           "roads": [{"id": "AB", "from": "A", "to": "B", "length_m": 200},
             {"id": "BC", "from": "B", "to": "C", "length_m": 200},
             {"id": "BD", "from": "B", "to": "D", "length_m": 180},
             {"id": "DC", "from": "D", "to": "C", "length_m": 180}],
           "banned_turns": [{"from": "A", "via": "B", "to": "C"}]}"#,
    )
    .unwrap();
    let toml = format!(
        "name = \"turns\"\nseed = 3\n[network]\nfile = \"{}\"\n[fleet]\nvehicles = 40\n[radio]\nrbs = 4\n",
        net.display()
    );
    let scenario = Scenario::from_toml(&toml, dir.path()).unwrap();
    for router in ROUTERS {
        let mut e = Environment::new(scenario.clone()).unwrap();
        let id = |n: &str| e.network().intersection_by_name(n).unwrap();
        let (a, b, c) = (id("A"), id("B"), id("C"));
        let mut p = policy(&e, router, "round-robin", 3);
        e.set_expose_truth(p.needs_truth());
        e.reset(3);
        p.reset(3);
        let (mut refused, mut act) = (0, Action::default());
        while !e.is_done() {
            let obs = e.observation();
            let from_a: Vec<_> = obs
                .decisions
                .iter()
                .filter(|d| d.at == b && d.came.is_some_and(|l| e.network().link(l).from == a))
                .map(|d| d.vehicle)
                .collect();
            for v in from_a {
                let banned = Action {
                    next_hops: vec![NextHop {
                        vehicle: v,
                        next: c,
                    }],
                    grants: vec![],
                };
                let Err(err) = e.step(&banned) else {
                    panic!("{router}: the banned turn was taken")
                };
                assert_eq!(
                    err,
                    ActionError::BannedTurn {
                        vehicle: v,
                        from: a,
                        at: b,
                        next: c
                    }
                );
                assert!(err.to_string().contains("banned"), "{err}");
                refused += 1;
            }
            p.act_into(&e.observation(), &mut act).unwrap();
            e.step(&act).unwrap();
        }
        let m = e.metrics();
        assert_eq!(m.arrived, 40, "{router}: {m:?}");
        assert!(refused > 0, "{router}: some vehicle came from A to B");
    }
}
