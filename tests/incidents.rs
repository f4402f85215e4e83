//! Incidents in the world model (issue #27 §1): the truth slows at once, the BS is not told,
//! the same seed replays the same incidents, and a bad `[[incident]]` is refused by name.

use agdrp::cli::load_scenario;
use agdrp::model::RoadId;
use agdrp::policy::{analytic, Policy};
use agdrp::sim::{run_episode, Environment, Scenario, ScenarioError};
use proptest::prelude::*;
use std::path::Path;

fn tiny_with(extra: &str) -> Result<Scenario, ScenarioError> {
    let text = format!(
        "name = \"tiny-incidents\"\nseed = 7\nmax_steps = 5000\n[network]\nrows = 2\ncols = 3\n\
         [fleet]\nvehicles = 6\n[radio]\nrbs = 2\n{extra}"
    );
    let s = Scenario::from_toml(&text, Path::new("."))?;
    s.build_network()?;
    Ok(s)
}

fn run(scenario: Scenario, router: &str, seed: u64) -> (agdrp::sim::RunSummary, Environment) {
    let mut env = Environment::new(scenario).unwrap();
    let p = env.scenario().policy.router_params();
    let mut policy = analytic(router, "round-robin", env.network(), p, seed).unwrap();
    let s = run_episode(&mut env, &mut policy, seed).unwrap();
    (s, env)
}

#[test]
fn a_scripted_incident_slows_the_road_it_blocks_and_only_the_truth_knows_at_once() {
    let (base, env) = run(tiny_with("").unwrap(), "shortest-free-flow", 7);
    // The road the static router sends the most vehicles over, blocked for the whole episode.
    let net = env.network().clone();
    let times = env.road_travel_times_s();
    let (busiest, base_time) = (0..net.num_roads())
        .filter_map(|r| times[r].map(|t| (r, t)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let name = net.road_name(RoadId::from_index(busiest)).to_string();
    let with = |factor: f64| {
        tiny_with(&format!(
            "[[incident]]\nroad = \"{name}\"\nat_s = 0\nfor_s = 10000\ncapacity_factor = {factor}\n"
        ))
        .unwrap()
    };
    // A quarter of its capacity: slower, still traversed within the episode.
    let (hit, env) = run(with(0.25), "shortest-free-flow", 7);
    let after = env.road_travel_times_s()[busiest].expect("still traversed: the route is static");
    assert!(after > base_time, "{after} vs {base_time} s on {name}");
    assert!(hit.metrics.mean_vehicle_travel_time_s > base.metrics.mean_vehicle_travel_time_s);
    let i = hit.metrics.incidents.expect("incident keys");
    assert_eq!(i.incidents, 1);
    assert!(i.incident_entries > 0);
    assert!(
        base.metrics.incidents.is_none(),
        "no incident keys without incidents"
    );

    // A tenth, and a vehicle on it: the truth's travel time there is several times free flow,
    // far above the BS's estimate of it, which uses the nominal capacity.
    let mut env = Environment::new(with(0.1)).unwrap();
    env.set_expose_truth(true);
    let p = env.scenario().policy.router_params();
    let mut policy = analytic("shortest-free-flow", "round-robin", env.network(), p, 7).unwrap();
    let mut action = agdrp::policy::Action::default();
    let links = env
        .network()
        .road_links(RoadId::from_index(busiest))
        .to_vec();
    let mut seen = false;
    while !env.is_done() && !seen {
        policy.act_into(&env.observation(), &mut action).unwrap();
        env.step(&action).unwrap();
        for &l in &links {
            if env.true_flows()[l.index()] > 0 {
                let obs = env.observation();
                let truth = obs.truth.unwrap().link_travel_time_s[l.index()];
                let est = env.bs().estimate(&net, l).travel_time_s;
                let ff = net.link(l).free_flow_s;
                assert!(truth > 5.0 * ff, "truth {truth} s, free flow {ff} s");
                assert!(
                    est < truth,
                    "the BS cannot know: estimate {est} vs truth {truth}"
                );
                seen = true;
            }
        }
    }
    assert!(seen, "a vehicle entered the blocked road");
}

#[test]
fn random_incidents_replay_the_same_for_the_same_seed_and_differ_for_another() {
    let s = load_scenario("incidents").unwrap();
    let (a, ea) = run(s.clone(), "travel-time", 3);
    let (b, eb) = run(s.clone(), "travel-time", 3);
    let (_, ec) = run(s, "travel-time", 4);
    assert_eq!(ea.incidents(), eb.incidents());
    assert_ne!(ea.incidents(), ec.incidents());
    assert_eq!(a.metrics, b.metrics);
    assert!(a.metrics.incidents.unwrap().incidents > 0);
}

#[test]
fn the_incidents_scenario_keeps_the_papers_fleet_so_incidents_are_what_changes() {
    let paper = load_scenario("paper").unwrap();
    let mut inc = load_scenario("incidents").unwrap();
    assert!(inc.incidents.per_road_hour > 0.0);
    inc.incidents = Default::default();
    // What the server serves by default there (its measured best) is no part of the world.
    assert!(inc.policy.serve.is_some());
    inc.policy.serve = None;
    inc.name = paper.name.clone();
    inc.description = paper.description.clone();
    assert_eq!(
        inc, paper,
        "only the incidents differ from the paper's scenario"
    );
}

#[test]
fn a_bad_incident_is_refused_naming_it_and_its_field() {
    let refused = |extra: &str| tiny_with(extra).unwrap_err().to_string();
    let e = refused("[[incident]]\nroad = \"nowhere\"\nat_s = 0\nfor_s = 10\n");
    assert!(e.contains("\"nowhere\"") && e.contains("incident 0"), "{e}");
    let ok = "road = \"r0c0-r0c1\"\nat_s = 0\nfor_s = 10\n";
    let e = refused(&format!(
        "[[incident]]\n{ok}[[incident]]\n{ok}capacity_factor = 0\n"
    ));
    assert!(
        e.contains("incident 1") && e.contains("capacity_factor"),
        "{e}"
    );
    let e = refused("[[incident]]\nroad = \"r0c0-r0c1\"\nat_s = -1\nfor_s = 10\n");
    assert!(e.contains("at_s"), "{e}");
    let e = refused("[incidents]\nper_road_hour = -1\n");
    assert!(e.contains("incidents.per_road_hour"), "{e}");
    let e = refused("[[incident]]\nroad = \"r0c0-r0c1\"\nat_s = 0\nfor_s = 1\nspeed = 3\n");
    assert!(e.contains("speed"), "an unknown key is named: {e}");
}

#[test]
fn with_the_probe_estimator_the_bs_sees_a_blocked_road_from_its_vehicles_reports_and_bpr_alone_does_not(
) {
    // The road the static router uses first, blocked to a tenth from the start.
    let (_, env) = run(tiny_with("").unwrap(), "shortest-free-flow", 7);
    let net = env.network().clone();
    let times = env.road_travel_times_s();
    let busiest = (0..net.num_roads())
        .filter_map(|r| times[r].map(|t| (r, t)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap()
        .0;
    let name = net.road_name(RoadId::from_index(busiest)).to_string();
    let incident = format!(
        "[[incident]]\nroad = \"{name}\"\nat_s = 0\nfor_s = 10000\ncapacity_factor = 0.1\n"
    );
    let watch = |probe: &str| {
        let s = tiny_with(&format!("[traffic]\n{probe}\n{incident}"));
        let mut env = Environment::new(s.unwrap()).unwrap();
        let p = env.scenario().policy.router_params();
        let mut policy =
            analytic("shortest-free-flow", "round-robin", env.network(), p, 7).unwrap();
        let mut action = agdrp::policy::Action::default();
        let links = env
            .network()
            .road_links(RoadId::from_index(busiest))
            .to_vec();
        // The largest ratio of the BS's estimate to the BPR-on-reports one over the episode.
        let mut most = 1.0f64;
        while !env.is_done() {
            policy.act_into(&env.observation(), &mut action).unwrap();
            env.step(&action).unwrap();
            for &l in &links {
                let est = env.bs().estimate(&net, l);
                let bpr = env.scenario().bpr();
                let prior = net.link(l).free_flow_s * bpr.factor(est.flow, net.link(l).capacity);
                most = most.max(est.travel_time_s / prior);
            }
        }
        (most, env.metrics().incidents.expect("incident keys"))
    };
    let (with, seen) = watch("probe_half_life_s = 30");
    let (without, unseen) = watch("");
    assert!(with > 3.0, "the probe saw the blocked road: {with}");
    assert!(without < 1.5, "BPR alone cannot: {without}");
    assert_eq!((seen.incidents_started, seen.incidents_detected), (1, 1));
    let delay = seen.mean_detection_delay_s.expect("detected");
    assert!(
        delay > 0.0,
        "not before a vehicle on it reported twice: {delay}"
    );
    assert_eq!(
        (unseen.incidents_started, unseen.incidents_detected),
        (1, 0)
    );
    assert_eq!(unseen.mean_detection_delay_s, None);
}

#[test]
fn a_scenarios_aoi_guarantee_holds_for_every_cv_through_the_episode() {
    // 6 CVs, 2 RBs: a bound of 2 slots is just feasible (6 = N·(2 + 1)).
    let s = tiny_with("[policy]\naoi_guarantee_slots = 2\n").unwrap();
    let mut env = Environment::new(s).unwrap();
    let p = env.scenario().policy.router_params();
    assert_eq!(p.aoi_guarantee_slots, Some(2));
    let mut policy = analytic("travel-time", "aoi-guaranteed", env.network(), p, 7).unwrap();
    let mut action = agdrp::policy::Action::default();
    let (mut worst, mut slots) = (0, 0);
    while !env.is_done() {
        policy.act_into(&env.observation(), &mut action).unwrap();
        env.step(&action).unwrap();
        slots += 1;
        // The initial AoI (5 slots) is the fleet's, not the scheduler's: from slot 10 on.
        if slots > 10 {
            for (v, _, active) in env.true_positions() {
                if active {
                    worst = worst.max(env.bs().aoi(v));
                }
            }
        }
    }
    assert!(worst <= 2, "worst AoI {worst} slots against a bound of 2");
    // The episode's max AoI (after each CV's first report) says the same.
    let max = env.metrics().max_aoi_slots;
    assert!((1..=2).contains(&max), "max_aoi_slots {max}");
    // Random grants keep no such bound.
    let mut env = Environment::new(tiny_with("").unwrap()).unwrap();
    let p = env.scenario().policy.router_params();
    let mut random = analytic("travel-time", "random", env.network(), p, 7).unwrap();
    let r = run_episode(&mut env, &mut random, 7).unwrap();
    assert!(r.metrics.max_aoi_slots > 2, "{}", r.metrics.max_aoi_slots);
}

#[test]
fn routers_that_read_no_estimate_drive_the_same_journeys_under_every_scheduler() {
    // What the city table leans on (docs/RESULTS.md): shortest-free-flow routes on free-flow
    // times and the oracle on the truth, so the RB grants change what the BS knows (AoI, the
    // probe's picture) but not one journey, with incidents, demand and the probe estimator on.
    let world = "[traffic]\nprobe_half_life_s = 30\nprobe_prior_reports = 1\n\
                 [demand]\nper_hour = 3600\nuntil_s = 60\n\
                 [incidents]\nper_road_hour = 6\nmean_duration_s = 60\ncapacity_factor = 0.1\n";
    for router in ["shortest-free-flow", "oracle"] {
        let mut runs = Vec::new();
        for scheduler in ["round-robin", "max-age-first", "random", "aoi-guaranteed"] {
            let mut env = Environment::new(tiny_with(world).unwrap()).unwrap();
            let p = env.scenario().policy.router_params();
            let mut policy = analytic(router, scheduler, env.network(), p, 3).unwrap();
            let s = run_episode(&mut env, &mut policy, 3).unwrap();
            runs.push((scheduler, s.metrics));
        }
        let (_, rr) = &runs[0];
        assert!(
            rr.arrived > 6,
            "{router}: demand added CVs ({} arrived)",
            rr.arrived
        );
        for (scheduler, m) in &runs[1..] {
            assert_eq!(
                (m.arrived, m.steps, m.mean_vehicle_travel_time_s.to_bits()),
                (
                    rr.arrived,
                    rr.steps,
                    rr.mean_vehicle_travel_time_s.to_bits()
                ),
                "{router} + {scheduler} against round-robin"
            );
        }
        // ...while the grants themselves differ: random ones leave some CV staler.
        let random = &runs[2].1;
        assert_ne!(
            random.mean_aoi_slots.to_bits(),
            rr.mean_aoi_slots.to_bits(),
            "{router}"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Any numbers: either refused naming a field, or every incident drawn holds for at least
    /// one slot and the episode runs.
    #[test]
    fn any_incident_numbers_are_refused_by_name_or_run(
        at_s in prop_oneof![Just(-1.0f64), Just(f64::NAN), 0.0f64..100.0],
        for_s in prop_oneof![Just(0.0f64), Just(f64::INFINITY), 0.01f64..100.0],
        factor in prop_oneof![Just(0.0f64), Just(1.5f64), 0.01f64..1.0],
        rate in prop_oneof![Just(-0.5f64), 0.0f64..100.0],
    ) {
        let extra = format!(
            "[incidents]\nper_road_hour = {rate}\n[[incident]]\nroad = \"r0c0-r0c1\"\n\
             at_s = {at_s}\nfor_s = {for_s}\ncapacity_factor = {factor}\n"
        );
        let extra = extra.replace("NaN", "nan"); // TOML spells it so (and `inf` as Rust does)
        match tiny_with(&extra) {
            Err(e) => {
                let e = e.to_string();
                prop_assert!(
                    ["at_s", "for_s", "capacity_factor", "per_road_hour"].iter().any(|f| e.contains(f)),
                    "{e}"
                );
            }
            Ok(s) => {
                let (_, env) = run(s, "travel-time", 1);
                prop_assert!(!env.incidents().is_empty());
                for i in env.incidents().incidents() {
                    prop_assert!(i.until_slot > i.from_slot);
                    prop_assert!(i.capacity_factor > 0.0 && i.capacity_factor <= 1.0);
                }
            }
        }
    }
}
