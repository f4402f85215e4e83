//! Unit tests of the training loop with a backend-free stand-in agent.

use super::*;
use crate::agent::config::AgentConfig;
use crate::agent::spec::Objective;
use crate::agent::{AgentError, Batch, NamedArray};
use crate::policy::decode::RbDecoding;
use crate::policy::decode::RouteDecoding;
use crate::policy::decode::RouteGuard;
use crate::policy::encoding::{PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM};
use crate::sim::Scenario;

/// A backend-free stand-in agent: constant actions, counts updates.
struct Constant {
    obs: usize,
    act: usize,
    updates: usize,
}

impl Agent for Constant {
    fn algo(&self) -> Algo {
        Algo::Sac
    }
    fn obs_dim(&self) -> usize {
        self.obs
    }
    fn act_dim(&self) -> usize {
        self.act
    }
    fn act(&mut self, _obs: &[f32], n: usize, _explore: bool, _rng: &mut Rng) -> Vec<f32> {
        // Prefer North, then East: a CV still moves; RB priority constant.
        (0..n)
            .flat_map(|_| [0.5, 0.4, 0.0, 0.0, 0.0])
            .take(n * self.act)
            .collect()
    }
    fn update(&mut self, batch: &Batch, _rng: &mut Rng) -> UpdateStats {
        assert_eq!(batch.obs.len(), batch.n * self.obs);
        self.updates += 1;
        UpdateStats::default()
    }
    fn state(&self) -> Vec<NamedArray> {
        Vec::new()
    }
    fn load_state(&mut self, _arrays: &[NamedArray]) -> Result<(), AgentError> {
        Ok(())
    }
    fn actor_state(&self) -> Vec<NamedArray> {
        Vec::new()
    }
}

fn config(idle: Option<usize>) -> TrainConfig {
    let scenario = Scenario::from_toml(
        "name = \"t\"\n[fleet]\nvehicles = 12\n[radio]\nrbs = 3\n",
        std::path::Path::new("."),
    )
    .unwrap();
    TrainConfig {
        objective: Objective::Agdrp,
        encoding: EncodingKind::PerVehicle,
        episodes: 1,
        steps_per_episode: 400,
        checkpoint_every: 1,
        vary_seed: false,
        scenario_sha256: String::new(),
        scenario,
        agent: AgentConfig {
            warmup_steps: 10,
            batch_size: 8,
            ..AgentConfig::default()
        },
        progress_shaping: 1.0,
        progress_potential: ProgressPotential::FreeFlow,
        idle_transitions_per_step: idle,
        aoi_credit: 0.0,
        rb_decoding: RbDecoding::Priority,
        route_decoding: RouteDecoding::Argmax,
        route_guard: RouteGuard::None,
        select: None,
    }
}

/// A per-vehicle trainer of `cfg` driven by the [`Constant`] agent.
fn constant_trainer(cfg: TrainConfig) -> Trainer {
    let agent = Box::new(Constant {
        obs: PER_VEHICLE_OBS_DIM,
        act: PER_VEHICLE_ACT_DIM,
        updates: 0,
    });
    Trainer::new(cfg, agent).unwrap()
}

fn trainer(idle: Option<usize>) -> Trainer {
    constant_trainer(config(idle))
}

#[test]
fn every_cv_contributes_one_transition_per_slot_without_subsampling() {
    let mut t = trainer(None);
    let log = t.run_episode(&AtomicBool::new(false)).unwrap();
    // 12 CVs for 400 slots, minus slots after arrivals: at most 12 · 400 and, since few
    // arrive in 40 s, nearly all of them.
    assert!(
        t.replay.len() <= 12 * 400 && t.replay.len() > 12 * 390,
        "{}",
        t.replay.len()
    );
    assert_eq!(log.steps, 400);
    assert_eq!(log.updates, 400 - 10 + 1);
}

#[test]
fn subsampling_keeps_deciding_cvs_and_at_most_k_idle_ones_per_slot() {
    let mut t = trainer(Some(2));
    t.run_episode(&AtomicBool::new(false)).unwrap();
    // The first slot has all 12 CVs deciding; later slots keep ≤ 2 idle CVs + deciders.
    assert!(t.replay.len() < 12 + 400 * 5, "{}", t.replay.len());
    assert!(t.replay.len() >= 12 + 399 * 2, "{}", t.replay.len());
}

#[test]
fn a_stopped_episode_returns_nothing_and_counts_no_episode() {
    let mut t = trainer(None);
    assert!(t.run_episode(&AtomicBool::new(true)).is_none());
    assert_eq!(t.episode, 0);
}

#[test]
fn the_aoi_credit_charges_each_cv_its_own_next_aoi() {
    let mut plain = trainer(None);
    let mut credited = trainer(None);
    credited.cfg.aoi_credit = 2.0;
    plain.run_episode(&AtomicBool::new(false)).unwrap();
    credited.run_episode(&AtomicBool::new(false)).unwrap();
    assert_eq!(plain.replay.len(), credited.replay.len());
    let a = plain.replay.sample(256, &mut Rng::new(9, 0));
    let b = credited.replay.sample(256, &mut Rng::new(9, 0));
    let od = PER_VEHICLE_OBS_DIM;
    let mut charged = 0;
    for i in 0..a.n {
        let own_next_aoi = b.next_obs[i * od];
        // w' = 1: r = r_team + shaping − 2·AoI_v(t+1)/(V/N); terminal rows are not charged.
        let want = a.rew[i]
            - if b.done[i] > 0.5 {
                0.0
            } else {
                2.0 * own_next_aoi
            };
        // Observations are stored as f16: allow its rounding of the AoI feature.
        let tol = 1e-3 + 0.01 * own_next_aoi.abs();
        assert!((b.rew[i] - want).abs() < tol, "{} vs {want}", b.rew[i]);
        charged += (own_next_aoi > 0.0) as usize;
    }
    assert!(charged > a.n / 2, "most sampled CVs carry some AoI");
}

#[test]
fn the_route_reward_is_the_reward_without_its_aoi_terms() {
    let mut split = config(None);
    split.aoi_credit = 2.0;
    split.agent.route_critic = Some(crate::agent::RouteCritic::per_vehicle_directions());
    let mut split = constant_trainer(split);
    // The travel-time objective (w′ = 0) on the same seed and constant actions: the same
    // transitions, whose reward has no AoI terms at all.
    let mut tt = config(None);
    tt.objective = Objective::TravelTime;
    let mut tt = constant_trainer(tt);
    split.run_episode(&AtomicBool::new(false)).unwrap();
    tt.run_episode(&AtomicBool::new(false)).unwrap();
    assert_eq!((split.replay.rewards(), tt.replay.rewards()), (2, 1));
    assert_eq!(split.replay.len(), tt.replay.len());
    let a = split.replay.sample(256, &mut Rng::new(9, 0));
    let b = tt.replay.sample(256, &mut Rng::new(9, 0));
    assert_eq!(a.obs, b.obs);
    for (r, want) in a.rew_route.iter().zip(&b.rew) {
        assert!((r - want).abs() < 1e-5, "{r} vs {want}");
    }
    let dearer = a
        .rew
        .iter()
        .zip(&a.rew_route)
        .filter(|(r, q)| r < q)
        .count();
    assert!(dearer > a.n / 2, "the AoI terms cost most rows something");
}

#[test]
fn the_estimated_potential_trains_and_shapes_differently_from_free_flow() {
    let make = |potential| {
        let mut cfg = config(None);
        cfg.progress_shaping = 5.0;
        cfg.progress_potential = potential;
        let mut t = constant_trainer(cfg);
        t.run_episode(&AtomicBool::new(false)).unwrap();
        t
    };
    let (ff, est) = (
        make(ProgressPotential::FreeFlow),
        make(ProgressPotential::Estimated),
    );
    // Same seed and the same constant actions: the same transitions, other rewards.
    assert_eq!(ff.replay.len(), est.replay.len());
    let a = ff.replay.sample(256, &mut Rng::new(9, 0));
    let b = est.replay.sample(256, &mut Rng::new(9, 0));
    assert_eq!(a.obs, b.obs);
    assert!(b.rew.iter().all(|r| r.is_finite()));
    let differ = a.rew.iter().zip(&b.rew).filter(|(x, y)| x != y).count();
    assert!(differ > 0, "T̂ never moved the progress term");
}

#[test]
fn residual_decoding_brings_home_more_cvs_than_argmax_for_the_same_constant_actor() {
    let arrived = |route| {
        let mut cfg = config(Some(2));
        cfg.steps_per_episode = 3000;
        cfg.route_decoding = route;
        constant_trainer(cfg)
            .run_episode(&AtomicBool::new(false))
            .unwrap()
            .arrived
    };
    // "North, else east" under argmax only brings home CVs whose destination lies that
    // way; under residual the same outputs are a bias on Dijkstra on T̂ (strong enough to
    // make some CVs circle: a constant bias is not a trained correction).
    let (argmax, residual) = (
        arrived(RouteDecoding::Argmax),
        arrived(RouteDecoding::Residual),
    );
    assert!(
        argmax < residual && residual >= 6,
        "argmax {argmax} vs residual {residual} of 12 home"
    );
}
