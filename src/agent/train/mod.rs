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

use super::config::Algo;
use super::noise::NoiseProcess;
use super::replay::ReplayBuffer;
use super::spec::{EncodingKind, EpisodeLog, TrainConfig};
use super::{Agent, UpdateStats};
use crate::model::rng::Rng;
use crate::policy::decode::{decode_central, decode_per_vehicle, PerVehicleDecoding};
use crate::policy::encoding::{active_rows, Encoder};
use crate::policy::potential::{Potential, ProgressPotential};
use crate::policy::slots::SlotLayout;
use crate::policy::Action;
use crate::sim::Environment;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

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
    /// A decision's slots (`per-link` encoding), reused.
    slots: Vec<Option<crate::model::LinkId>>,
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
        if cfg.encoding == EncodingKind::Central && env.scenario().demand.is_on() {
            return Err(crate::sim::ScenarioError::CentralWithDemand {
                scenario: env.scenario().name.clone(),
            });
        }
        if let (false, Err(e)) = (
            cfg.encoding == EncodingKind::PerLink,
            env.network().compass(),
        ) {
            return Err(crate::sim::ScenarioError::NoCompass {
                scenario: env.scenario().name.clone(),
                clash: Box::new(e.clone()),
            });
        }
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
                .with_route_guard(cfg.route_guard)
                .with_layout(match cfg.encoding {
                    EncodingKind::PerLink => SlotLayout::for_network(env.network()),
                    _ => SlotLayout::Compass,
                }),
            slots: Vec::new(),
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
            EncodingKind::PerVehicle | EncodingKind::PerLink => {
                let (rows, waiting) = active_rows(&obs);
                let od = self.agent.obs_dim();
                obs_out.resize(rows.len() * od, 0.0);
                std::mem::swap(&mut self.potential, &mut self.prev_potential);
                self.potential
                    .refresh(obs.network, self.encoder.estimates());
                for (i, (v, w)) in rows.iter().zip(&waiting).enumerate() {
                    let row = &mut obs_out[i * od..(i + 1) * od];
                    match self.cfg.encoding {
                        EncodingKind::PerLink => self.encoder.per_link(
                            &obs,
                            *v,
                            *w,
                            self.decoding.layout,
                            &mut self.slots,
                            row,
                        ),
                        _ => self.encoder.per_vehicle(&obs, *v, *w, row),
                    }
                    // Free-flow Φ is feature 3 (a test holds them equal): not computed twice.
                    let (phi, phi_prev) = match self.potential.kind() {
                        ProgressPotential::FreeFlow => {
                            let f = obs_out[i * od + 3];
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
        let per_vehicle = self.cfg.encoding.is_per_cv();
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
                EncodingKind::PerVehicle | EncodingKind::PerLink => {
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
mod tests;
