//! Continuous demand (issue #27 §1): vehicles enter through the run at the configured rate, the
//! same seed replays the same entries, the initial fleet is unchanged by them, ids of CVs that
//! left are reused, and a run whose entries stop counts every CV's journey.

use agdrp::cli::load_scenario;
use agdrp::model::Position;
use agdrp::policy::analytic;
use agdrp::sim::{run_episode, Environment, Scenario, ScenarioError};
use std::path::Path;

fn tiny_with(extra: &str) -> Result<Scenario, ScenarioError> {
    let text = format!(
        "name = \"tiny-demand\"\nseed = 3\nmax_steps = 20000\n[network]\nrows = 3\ncols = 3\n\
         [fleet]\nvehicles = 6\n[radio]\nrbs = 2\n{extra}"
    );
    Scenario::from_toml(&text, Path::new("."))
}

fn run(scenario: Scenario, seed: u64) -> (agdrp::sim::RunSummary, Environment) {
    let mut env = Environment::new(scenario).unwrap();
    let p = env.scenario().policy.router_params();
    let mut policy = analytic("travel-time", "round-robin", env.network(), p, seed).unwrap();
    let s = run_episode(&mut env, &mut policy, seed).unwrap();
    (s, env)
}

#[test]
fn vehicles_enter_at_the_configured_rate_and_every_journey_is_counted() {
    // A CV every 5 s for 1,500 s, then the cell drains.
    let s = tiny_with("[demand]\nper_hour = 720\nuntil_s = 1500\n").unwrap();
    let (r, env) = run(s, 3);
    let m = &r.metrics;
    // 6 at t = 0 plus ~300 entries (Poisson: ±3σ ≈ ±52).
    assert!((6 + 248..=6 + 352).contains(&m.vehicles), "{}", m.vehicles);
    assert_eq!(m.arrived, m.vehicles, "entries stop, so the run ends empty");
    assert!(m.steps > 15_000, "the run lasts past the last entry");
    // Ids of CVs that left are reused: the tables hold the peak, not every journey.
    assert!(
        env.bs().vehicles().len() < m.vehicles / 3,
        "{} records for {} CVs",
        env.bs().vehicles().len(),
        m.vehicles
    );
}

#[test]
fn the_same_seed_replays_the_same_entries_and_another_seed_does_not() {
    let s = tiny_with("[demand]\nper_hour = 1800\nuntil_s = 300\n").unwrap();
    let (a, _) = run(s.clone(), 5);
    let (b, _) = run(s.clone(), 5);
    let (c, _) = run(s, 6);
    assert_eq!(a.metrics, b.metrics);
    assert_ne!(a.metrics.vehicles, 0);
    assert!(a.metrics != c.metrics);
}

#[test]
fn the_initial_fleet_and_the_incidents_are_the_same_with_demand_on_or_off() {
    let inc = "[incidents]\nper_road_hour = 20\nmean_duration_s = 60\n";
    let off = Environment::new(tiny_with(inc).unwrap()).unwrap();
    let on =
        Environment::new(tiny_with(&format!("{inc}[demand]\nper_hour = 3600\n")).unwrap()).unwrap();
    assert!(!off.incidents().is_empty());
    assert_eq!(off.incidents(), on.incidents());
    let start = |e: &Environment| -> Vec<(Position, agdrp::model::IntersectionId)> {
        e.bs()
            .vehicles()
            .iter()
            .map(|v| (v.reported, v.destination))
            .collect()
    };
    assert_eq!(start(&off), start(&on));
}

#[test]
fn without_an_end_to_entries_the_run_lasts_to_its_cap() {
    let mut s = tiny_with("[demand]\nper_hour = 3600\n").unwrap();
    s.max_steps = 3000;
    let (r, _) = run(s, 3);
    assert_eq!(r.metrics.steps, 3000);
    assert!(r.metrics.arrived < r.metrics.vehicles);
}

#[test]
fn a_bad_demand_section_is_refused_by_name() {
    for (body, key) in [
        ("[demand]\nper_hour = -1\n", "demand.per_hour"),
        ("[demand]\nper_hour = 1\nuntil_s = -5\n", "demand.until_s"),
        (
            "[demand]\nper_hour = 1\nprofile = [[100, 1], [50, 2]]\n",
            "demand.profile at_s",
        ),
        (
            "[demand]\nper_hour = 1\nprofile = [[0, -2]]\n",
            "demand.profile factor",
        ),
        ("[demand]\nrate = 3\n", "rate"),
    ] {
        let e = tiny_with(body).unwrap_err().to_string();
        assert!(e.contains(key), "{body:?}: {e}");
    }
}

#[test]
fn city_incidents_is_a_built_in_with_demand_incidents_and_the_probe_estimator() {
    let s = load_scenario("city-incidents").unwrap();
    assert!(s.demand.is_on());
    assert!(s.incidents.per_road_hour > 0.0);
    assert!(s.traffic.probe_half_life_s.is_some());
    let net = s.build_network().unwrap();
    assert_eq!((net.num_intersections(), net.num_roads()), (400, 760));
    // Demand sustains the initial fleet: entries over the steady state ≈ fleet / journey time.
    let per_s = s.demand.per_hour / 3600.0;
    assert!((per_s * 600.0 - s.fleet.vehicles as f64).abs() / (s.fleet.vehicles as f64) < 0.2);
}
