//! The training loop (backend-free): environment ↔ encoding ↔ agent ↔ replay buffer.
//!
//! Per-vehicle encoding: every active CV contributes its own transition each slot
//! `(s_v, a_v, r_v, s'_v, done_v)`, r_v = the team reward r_t plus the CV's progress and
//! own-AoI terms (`progress_shaping`, `aoi_credit`) — and, for an agent with a route critic,
//! beside it the route reward r_v minus both AoI terms; `done_v = 1` when the CV arrived
//! (its episode ended), and a time-limit cut (`steps_per_episode` or `max_steps`) is not
//! terminal — its transitions bootstrap. Central encoding: one transition per slot.
//! Before `warmup_steps` environment steps actions are uniform in [−1, 1]; then SAC samples
//! from its policy and DDPG adds [`NoiseProcess`] noise (one process per CV). After warm-up,
//! `updates_per_step` gradient updates follow every environment step.

use super::config::{AgentConfig, Algo};
use super::noise::NoiseProcess;
use super::replay::ReplayBuffer;
use super::{Agent, UpdateStats};
use crate::model::rng::Rng;
use crate::policy::decode::{
    decode_central, decode_per_vehicle, PerVehicleDecoding, RbDecoding, RouteDecoding, RouteGuard,
};
use crate::policy::encoding::{active_rows, Encoder, PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM};
use crate::policy::potential::{Potential, ProgressPotential};
use crate::policy::Action;
use crate::sim::{Environment, Scenario};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// The two observation encodings (DESIGN.md §2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EncodingKind {
    Central,
    PerVehicle,
}

/// AGDRP (w′ > 0) or the paper's travel-time-only baseline (w′ = 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    Agdrp,
    TravelTime,
}

impl EncodingKind {
    pub fn name(self) -> &'static str {
        match self {
            EncodingKind::Central => "central",
            EncodingKind::PerVehicle => "per-vehicle",
        }
    }
    /// (obs_dim, act_dim) for a scenario.
    pub fn dims(self, env: &Environment) -> (usize, usize) {
        match self {
            EncodingKind::PerVehicle => (PER_VEHICLE_OBS_DIM, PER_VEHICLE_ACT_DIM),
            EncodingKind::Central => {
                let s = env.scenario();
                (
                    Encoder::central_obs_dim(s.fleet.vehicles, env.network()),
                    Encoder::central_act_dim(s.fleet.vehicles, s.radio.rbs),
                )
            }
        }
    }
}

impl Objective {
    pub fn name(self) -> &'static str {
        match self {
            Objective::Agdrp => "agdrp",
            Objective::TravelTime => "travel-time",
        }
    }
}

/// Everything that defines a training run; saved as `DIR/config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub objective: Objective,
    pub encoding: EncodingKind,
    pub episodes: u64,
    /// Table I: 1000 steps per episode (a time-limit cut, not terminal).
    pub steps_per_episode: u64,
    pub checkpoint_every: u64,
    /// The paper uses one fixed seed for every episode; `vary_seed` uses seed + episode.
    pub vary_seed: bool,
    pub scenario: Scenario,
    /// [`super::policy_file::scenario_sha256`] of `scenario`.
    pub scenario_sha256: String,
    pub agent: AgentConfig,
    /// Per-vehicle only: weight of the progress term added to each CV's reward,
    /// `Φ(s) − Φ(s')` with `Φ` = the CV's remaining time to its destination / τ_T as
    /// `progress_potential` estimates it. Negative for detours: it gives a routing choice an
    /// immediate signal that γ = 0.9 over 100 ms slots otherwise could not carry. 0 disables
    /// it. The logged reward is always the scenario's team reward.
    #[serde(default = "default_shaping")]
    pub progress_shaping: f64,
    /// Per-vehicle only: the remaining-time estimate behind the progress term
    /// ([`ProgressPotential`]: free-flow or on the BS's T̂; with T̂, s and s′ are both valued
    /// on slot t's estimates). Run directories written before it existed used `free-flow`.
    #[serde(default)]
    pub progress_potential: ProgressPotential,
    /// Per-vehicle only: transitions kept per slot from CVs that are not deciding a next hop
    /// (all deciding CVs are kept), so routing decisions are not drowned in the replay buffer.
    /// `None` keeps every CV's transition.
    #[serde(default = "default_idle")]
    pub idle_transitions_per_step: Option<usize>,
    /// Per-vehicle only: weight λ of the CV's own AoI in its reward, `−λ·w′·AoI_v(t+1)/(V/N)`
    /// (feature 0 of the next state; 0 once it arrived), added to the team reward. The team
    /// AoI term moves by ~1/V when one CV's RB priority changes, so with V = 200 a shared actor
    /// hardly sees what its priority does; the own term credits the CV that was (or was not)
    /// granted. Not potential-based: each CV is pushed to want a grant, and the decoder then
    /// serves equal priorities stalest first. Zero under the `travel-time` objective (w′ = 0)
    /// and in files written before it existed; 0 disables it.
    #[serde(default)]
    pub aoi_credit: f64,
    /// Per-vehicle only: how the RB output ranks CVs ([`RbDecoding`]); saved in the policy
    /// file. Run directories written before it existed used the paper's `priority`.
    #[serde(default)]
    pub rb_decoding: RbDecoding,
    /// Per-vehicle only: how the four direction outputs pick a next hop ([`RouteDecoding`]);
    /// saved in the policy file. Run directories written before it existed used the paper's
    /// `argmax`.
    #[serde(default)]
    pub route_decoding: RouteDecoding,
    /// Per-vehicle, residual decodings only: which directions the decoding may pick
    /// ([`RouteGuard`]); saved in the policy file. `none` in run directories written before
    /// it existed (and not written when `none`).
    #[serde(default, skip_serializing_if = "RouteGuard::is_none")]
    pub route_guard: RouteGuard,
    /// Checkpoint selection on held-out seeds ([`super::select`]); none in files written
    /// before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<super::select::SelectConfig>,
}

fn default_shaping() -> f64 {
    1.0
}
fn default_idle() -> Option<usize> {
    Some(4)
}

impl TrainConfig {
    /// The scenario as trained: `travel-time` zeroes w′.
    pub fn effective_scenario(&self) -> Scenario {
        let mut s = self.scenario.clone();
        if self.objective == Objective::TravelTime {
            s.reward.w_aoi = 0.0;
        }
        s
    }
}

/// One row of `metrics.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    pub episode: u64,
    pub seed: u64,
    pub steps: u64,
    pub total_reward: f64,
    pub mean_reward: f64,
    pub mean_aoi_slots: f64,
    pub mean_vehicle_travel_time_s: f64,
    pub mean_road_travel_time_s: f64,
    pub arrived: usize,
    pub updates: u64,
    pub updates_per_s: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    pub wall_s: f64,
}

/// The mutable state of a run; [`super::run_dir`] saves and restores it.
pub struct Trainer {
    pub cfg: TrainConfig,
    pub env: Environment,
    pub encoder: Encoder,
    /// Φ of the progress term on this slot's estimates and on the previous slot's (derived
    /// from `cfg`, not saved: an episode never resumes midway).
    potential: Potential,
    prev_potential: Potential,
    /// The per-vehicle decoding (derived from `cfg`; its Dijkstra cache is per slot).
    decoding: PerVehicleDecoding,
    pub agent: Box<dyn Agent>,
    pub replay: ReplayBuffer,
    pub noise: NoiseProcess,
    pub rng: Rng,
    /// Episodes completed.
    pub episode: u64,
    pub env_steps: u64,
    pub updates: u64,
}

/// One slot's encoding, buffers reused across slots.
#[derive(Default)]
struct Encoded {
    /// Vehicle index per row (per-vehicle) or `[0]` (central, while any CV is active).
    rows: Vec<usize>,
    obs: Vec<f32>,
    waiting: Vec<Option<crate::model::IntersectionId>>,
    /// Φ per row (per-vehicle only).
    phi: Vec<f32>,
    /// Φ per row on the previous slot's link estimates, so a transition's progress term
    /// values s and s′ on the same picture of the roads (per-vehicle only).
    phi_prev: Vec<f32>,
}

struct Pending {
    rows: Vec<usize>,
    obs: Vec<f32>,
    /// Φ per row (per-vehicle encoding only).
    phi: Vec<f32>,
    act: Vec<f32>,
    reward: f32,
    /// The team reward without its AoI term (stored only for a route critic).
    reward_route: f32,
}

impl Trainer {
    /// A fresh run. `agent` must have the encoding's dimensions.
    pub fn new(cfg: TrainConfig, agent: Box<dyn Agent>) -> Result<Self, crate::sim::ScenarioError> {
        let env = Environment::new(cfg.effective_scenario())?;
        let (obs_dim, act_dim) = cfg.encoding.dims(&env);
        assert_eq!(
            (agent.obs_dim(), agent.act_dim()),
            (obs_dim, act_dim),
            "agent dimensions"
        );
        let scales = env.scenario().reward_scales(env.network());
        let encoder = Encoder::new(env.network(), scales);
        let potential = Potential::new(env.network(), cfg.progress_potential, scales.time_s);
        Ok(Trainer {
            decoding: PerVehicleDecoding::new(cfg.rb_decoding, cfg.route_decoding)
                .with_route_guard(cfg.route_guard),
            prev_potential: potential.clone(),
            potential,
            replay: {
                let r = ReplayBuffer::new(obs_dim, act_dim, cfg.agent.replay_capacity);
                if cfg.agent.route_critic.is_some() {
                    r.with_route_reward()
                } else {
                    r
                }
            },
            noise: NoiseProcess::new(&cfg.agent.noise),
            rng: Rng::new(cfg.agent.seed, 0x7EA1),
            cfg,
            env,
            encoder,
            agent,
            episode: 0,
            env_steps: 0,
            updates: 0,
        })
    }

    /// Encodes the slot: the active rows, their features and waiting intersections, and (per
    /// vehicle) each row's Φ for the progress term.
    fn encode(&mut self, out: &mut Encoded) {
        let obs = self.env.observation();
        self.encoder.refresh(&obs);
        let Encoded {
            rows: rows_out,
            obs: obs_out,
            waiting: waiting_out,
            phi: phi_out,
            phi_prev: phi_prev_out,
        } = out;
        rows_out.clear();
        obs_out.clear();
        waiting_out.clear();
        phi_out.clear();
        phi_prev_out.clear();
        match self.cfg.encoding {
            EncodingKind::PerVehicle => {
                let (rows, waiting) = active_rows(&obs);
                obs_out.resize(rows.len() * PER_VEHICLE_OBS_DIM, 0.0);
                std::mem::swap(&mut self.potential, &mut self.prev_potential);
                self.potential
                    .refresh(obs.network, self.encoder.estimates());
                for (i, (v, w)) in rows.iter().zip(&waiting).enumerate() {
                    self.encoder.per_vehicle(
                        &obs,
                        *v,
                        *w,
                        &mut obs_out[i * PER_VEHICLE_OBS_DIM..(i + 1) * PER_VEHICLE_OBS_DIM],
                    );
                    // Free-flow Φ is feature 3 (a test holds them equal): not computed twice.
                    let (phi, phi_prev) = match self.potential.kind() {
                        ProgressPotential::FreeFlow => {
                            let f = obs_out[i * PER_VEHICLE_OBS_DIM + 3];
                            (f, f)
                        }
                        ProgressPotential::Estimated => {
                            let phi = self.potential.phi(&obs, *v, *w);
                            // The first slot of a run has no previous picture (nor a
                            // pending transition that would read it).
                            let prev = if self.prev_potential.is_ready() {
                                self.prev_potential.phi(&obs, *v, *w)
                            } else {
                                phi
                            };
                            (phi, prev)
                        }
                    };
                    phi_out.push(phi);
                    phi_prev_out.push(phi_prev);
                }
                rows_out.extend(rows.iter().map(|v| v.index()));
                waiting_out.extend(waiting);
            }
            EncodingKind::Central => {
                let (d, _) = self.cfg.encoding.dims(&self.env);
                obs_out.resize(d, 0.0);
                self.encoder.central(&obs, obs_out);
                if self.env.bs().active_count() > 0 {
                    rows_out.push(0);
                }
            }
        }
    }

    /// Pushes the pending transitions now that the next observation is known: a row still
    /// active bootstraps from its next features; a row gone (its CV arrived; for the central
    /// encoding, the whole fleet) is terminal.
    fn complete(&mut self, p: &Pending, next: &Encoded) {
        let (next_rows, next_obs) = (&next.rows[..], &next.obs[..]);
        let (od, ad) = (self.agent.obs_dim(), self.agent.act_dim());
        let per_vehicle = self.cfg.encoding == EncodingKind::PerVehicle;
        let shaping = if per_vehicle {
            self.cfg.progress_shaping as f32
        } else {
            0.0
        };
        let credit = if per_vehicle {
            (self.cfg.aoi_credit * self.env.scenario().reward.w_aoi) as f32
        } else {
            0.0
        };
        // Which idle (non-deciding) rows to keep: a seeded sample without replacement.
        let mut keep = vec![true; p.rows.len()];
        if let (true, Some(k)) = (per_vehicle, self.cfg.idle_transitions_per_step) {
            let mut idle: Vec<usize> = (0..p.rows.len())
                .filter(|&i| p.obs[i * od + 1] < 0.5)
                .collect();
            if idle.len() > k {
                for i in 0..k {
                    let j = i + self.rng.below(idle.len() - i);
                    idle.swap(i, j);
                }
                for &i in &idle[k..] {
                    keep[i] = false;
                }
            }
        }
        let mut j = 0;
        for (i, &v) in p.rows.iter().enumerate() {
            while j < next_rows.len() && next_rows[j] < v {
                j += 1;
            }
            if !keep[i] {
                continue;
            }
            let s = &p.obs[i * od..(i + 1) * od];
            let a = &p.act[i * ad..(i + 1) * ad];
            let k = self.replay.rewards();
            if j < next_rows.len() && next_rows[j] == v {
                let s2 = &next_obs[j * od..(j + 1) * od];
                let (progress, own_aoi) = if per_vehicle {
                    (shaping * (p.phi[i] - next.phi_prev[j]), credit * s2[0])
                } else {
                    (0.0, 0.0)
                };
                // The route reward leaves out both AoI terms: the team's and the CV's own.
                let r = [p.reward + progress - own_aoi, p.reward_route + progress];
                self.replay.push(s, a, &r[..k], s2, false);
            } else {
                let progress = if per_vehicle { shaping * p.phi[i] } else { 0.0 };
                let r = [p.reward + progress, p.reward_route + progress];
                self.replay.push(s, a, &r[..k], s, true);
            }
        }
    }

    /// Runs one training episode; stops early (returning `None`) when `stop` is set.
    pub fn run_episode(&mut self, stop: &AtomicBool) -> Option<EpisodeLog> {
        let start = Instant::now();
        let seed = if self.cfg.vary_seed {
            self.cfg.agent.seed + self.episode
        } else {
            self.cfg.agent.seed
        };
        self.env.reset(seed);
        self.noise.reset();
        let ad = self.agent.act_dim();
        let mut enc = Encoded::default();
        let mut action = Action::default();
        let mut pending: Option<Pending> = None;
        let (mut n_upd, mut stats_sum) = (0u64, UpdateStats::default());
        let mut steps = 0;
        let upd_start = Instant::now();
        while steps < self.cfg.steps_per_episode && !self.env.is_done() {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            self.encode(&mut enc);
            if let Some(p) = pending.take() {
                self.complete(&p, &enc);
            }
            let Encoded {
                rows,
                obs,
                waiting,
                phi,
                ..
            } = &enc;
            let n = rows.len();
            let mut act = if self.env_steps < self.cfg.agent.warmup_steps {
                (0..n * ad)
                    .map(|_| self.rng.uniform(-1.0, 1.0) as f32)
                    .collect()
            } else {
                let mut a = self.agent.act(obs, n, true, &mut self.rng);
                if self.cfg.agent.algo == Algo::Ddpg {
                    let noise = self.noise.sample(rows, ad, &mut self.rng);
                    for (x, e) in a.iter_mut().zip(noise) {
                        *x = (*x + e).clamp(-1.0, 1.0);
                    }
                }
                a
            };
            act.truncate(n * ad);
            let o = self.env.observation();
            match self.cfg.encoding {
                EncodingKind::PerVehicle => {
                    let vids: Vec<_> = rows
                        .iter()
                        .map(|&i| crate::model::VehicleId::from_index(i))
                        .collect();
                    decode_per_vehicle(
                        &o,
                        self.encoder.estimates(),
                        &vids,
                        waiting,
                        &act,
                        &mut self.decoding,
                        &mut action,
                    );
                }
                EncodingKind::Central => decode_central(&o, &act, &mut action),
            }
            let step = self
                .env
                .step(&action)
                .expect("decoded actions are valid by construction");
            let (reward, reward_aoi) = (step.reward, step.info.reward_aoi);
            steps += 1;
            self.env_steps += 1;
            pending = Some(Pending {
                rows: rows.clone(),
                obs: obs.clone(),
                phi: phi.clone(),
                act,
                reward: reward as f32,
                reward_route: (reward - reward_aoi) as f32,
            });
            if self.env_steps >= self.cfg.agent.warmup_steps
                && self.replay.len() >= self.cfg.agent.batch_size
            {
                for _ in 0..self.cfg.agent.updates_per_step {
                    let batch = self.replay.sample(self.cfg.agent.batch_size, &mut self.rng);
                    let s = self.agent.update(&batch, &mut self.rng);
                    stats_sum.critic_loss += s.critic_loss;
                    stats_sum.actor_loss += s.actor_loss;
                    stats_sum.alpha = s.alpha;
                    n_upd += 1;
                }
            }
        }
        if let Some(p) = pending.take() {
            self.encode(&mut enc);
            self.complete(&p, &enc);
        }
        self.updates += n_upd;
        self.episode += 1;
        let m = self.env.metrics();
        let upd_s = upd_start.elapsed().as_secs_f64();
        Some(EpisodeLog {
            episode: self.episode,
            seed,
            steps,
            total_reward: m.total_reward,
            mean_reward: m.mean_reward,
            mean_aoi_slots: m.mean_aoi_slots,
            mean_vehicle_travel_time_s: m.mean_vehicle_travel_time_s,
            mean_road_travel_time_s: m.mean_road_travel_time_s,
            arrived: m.arrived,
            updates: n_upd,
            updates_per_s: if upd_s > 0.0 {
                n_upd as f64 / upd_s
            } else {
                0.0
            },
            critic_loss: if n_upd > 0 {
                stats_sum.critic_loss / n_upd as f64
            } else {
                f64::NAN
            },
            actor_loss: if n_upd > 0 {
                stats_sum.actor_loss / n_upd as f64
            } else {
                f64::NAN
            },
            alpha: stats_sum.alpha,
            wall_s: start.elapsed().as_secs_f64(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::{AgentError, Batch, NamedArray};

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
}
