//! Single-agent SAC, paper §III-C (Haarnoja et al., "Soft actor-critic: off-policy maximum
//! entropy deep reinforcement learning with a stochastic actor", ICML 2018; and "Soft
//! actor-critic algorithms and applications", 2018, for the temperature tuning and the
//! value-free variant).
//!
//! Actor: tanh-squashed Gaussian [1024, 512]; two critics Q₁, Q₂ [1024, 512, 256] used through
//! their minimum; entropy temperature φ. One update on a mini-batch:
//! 1. critics: with the value network (the paper's, `sac_value_network = true`)
//!    `y = r + γ(1 − done)·V'(s')`; without it `y = r + γ(1 − done)(min Q'ᵢ(s', ã') − φ log π(ã'|s'))`
//!    with ã' ~ π(·|s') and target critics Q'ᵢ. Minimise `mean (Qᵢ(s, a) − y)²` for each i;
//! 2. with ã = f(s, ε) ~ π(·|s) (reparameterised, one draw shared below) and the updated
//!    critics: actor `J_π = mean(φ log π(ã|s) − min Qᵢ(s, ã))`; value network [256, 256]
//!    `J_V = mean (V(s) − (min Qᵢ(s, ã) − φ log π(ã|s)))²`; temperature (auto tuning)
//!    `J(φ) = mean(−log φ · (log π(ã|s) + ē))` on log φ, ē = −act_dim by default;
//! 3. soft update of V' (or of Q'ᵢ) by τ.
//!
//! With a [`crate::agent::RouteCritic`] (a critic per head) a second pair, with its own V or
//! Q'ᵢ, does 1–3 on the batch's route reward, and the actor's `min Qᵢ(s, ã)` becomes
//! `min Qᵢ(s, ã_main) + min Q^route_i(s, ã_route)`: ã with the route components (resp. the
//! others) detached, so each pair's slope trains only its own components. The value-free
//! targets of both pairs share one ã'.
//!
//! Random draws per update, in order, from the caller's RNG: (value-free only) ε' `[n, act_dim]`
//! for ã', then ε `[n, act_dim]` for ã. `act(explore = true)` draws one ε `[n, act_dim]`.

use super::adam::Adam;
use super::nets::GaussianActor;
use super::sac_critics::{CriticPair, Streams};
use super::{
    collect_state, normal_noise, prefixed_vars, prior_penalty, restore_state, slice_to_tensor,
    sorted_vars, td_target, tensor_to_named, tensor_to_vec, BatchTensors, StateTensors,
};
use crate::agent::{Agent, AgentConfig, AgentError, Algo, Batch, NamedArray, UpdateStats};
use crate::model::rng::Rng;
use tch::{nn::VarStore, Device, Kind, Tensor};

const STREAM_ACTOR: u64 = 0x5A0;
const STREAMS_MAIN: Streams = Streams {
    critics: [0x5C1, 0x5C2],
    value: 0x5B0,
};
const STREAMS_ROUTE: Streams = Streams {
    critics: [0x5D1, 0x5D2],
    value: 0x5E0,
};

/// The soft state value `min(Q₁, Q₂) − φ log π` (the value network's regression target).
pub fn soft_value_target(q1: &Tensor, q2: &Tensor, logp: &Tensor, alpha: f64) -> Tensor {
    q1.minimum(q2) - logp * alpha
}

/// The value-free critic target `r + γ(1 − done)(min(Q'₁, Q'₂) − φ log π(ã'|s'))`.
pub fn soft_q_target(
    rew: &Tensor,
    done: &Tensor,
    q1_next: &Tensor,
    q2_next: &Tensor,
    logp_next: &Tensor,
    alpha: f64,
    gamma: f64,
) -> Tensor {
    td_target(
        rew,
        done,
        &soft_value_target(q1_next, q2_next, logp_next, alpha),
        gamma,
    )
}

/// The route critic pair and which action components it trains (1.0 there, 0.0 elsewhere,
/// `[act_dim]`).
struct RouteHead {
    critics: CriticPair,
    weights: Tensor,
}

/// The SAC agent.
pub struct Sac {
    cfg: AgentConfig,
    obs_dim: usize,
    act_dim: usize,
    device: Device,
    actor_vs: VarStore,
    actor: GaussianActor,
    actor_opt: Adam,
    critics: CriticPair,
    route: Option<RouteHead>,
    /// log φ, `[1]`; trainable only with automatic entropy tuning.
    log_alpha: Tensor,
    alpha_opt: Option<Adam>,
    target_entropy: f64,
}

impl Sac {
    /// A fresh agent initialised from `cfg.seed` (the config is assumed validated).
    pub fn new(
        cfg: &AgentConfig,
        obs_dim: usize,
        act_dim: usize,
        device: Device,
    ) -> Result<Self, AgentError> {
        let actor_vs = VarStore::new(device);
        let actor = GaussianActor::with_shape(
            &actor_vs.root(),
            cfg.actor_shape,
            obs_dim,
            &cfg.sac_actor_hidden,
            act_dim,
            &mut Rng::new(cfg.seed, STREAM_ACTOR),
        );
        let actor_opt = Adam::new(sorted_vars(&actor_vs), cfg.actor_lr, cfg.grad_clip_norm);
        let critics = CriticPair::new(cfg, obs_dim, act_dim, device, "", STREAMS_MAIN);
        let route = cfg.route_critic.as_ref().map(|r| {
            let mut w = vec![0f32; act_dim];
            for &c in &r.components {
                w[c] = 1.0;
            }
            RouteHead {
                critics: CriticPair::new(cfg, obs_dim, act_dim, device, "route.", STREAMS_ROUTE),
                weights: Tensor::from_slice(&w).to_device(device),
            }
        });
        let log_alpha = Tensor::from_slice(&[cfg.init_alpha.ln() as f32]).to_device(device);
        let (log_alpha, alpha_opt) = if cfg.auto_entropy {
            let la = log_alpha.set_requires_grad(true);
            let opt = Adam::new(
                vec![("log_alpha".into(), la.shallow_clone())],
                cfg.alpha_lr,
                None,
            );
            (la, Some(opt))
        } else {
            (log_alpha, None)
        };
        Ok(Sac {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            device,
            actor_vs,
            actor,
            actor_opt,
            critics,
            route,
            log_alpha,
            alpha_opt,
            target_entropy: cfg.target_entropy_for(act_dim),
        })
    }

    /// The current entropy temperature φ.
    pub fn alpha(&self) -> f64 {
        self.log_alpha.exp().double_value(&[0])
    }

    /// The regression targets of the main pair and (with a route head) of the route pair, for
    /// a batch (no gradient); in the value-free variant one draw ε' gives both their ã'.
    fn critic_targets_of(
        &self,
        b: &BatchTensors,
        alpha: f64,
        rng: &mut Rng,
    ) -> (Tensor, Option<Tensor>) {
        let gamma = self.cfg.gamma;
        let next = self.critics.needs_next_action().then(|| {
            let eps = normal_noise(rng, b.rew.size()[0] as usize, self.act_dim, self.device);
            tch::no_grad(|| self.sample_masked(&b.next_obs, &eps, b.mask.as_ref().map(|m| &m.1)))
        });
        let y = self.critics.target(b, &b.rew, next.as_ref(), alpha, gamma);
        let y_route = self.route.as_ref().map(|r| {
            let rew = b
                .rew_route
                .as_ref()
                .expect("an agent with a route critic needs the batch's route reward");
            r.critics.target(b, rew, next.as_ref(), alpha, gamma)
        });
        (y, y_route)
    }
}

impl Sac {
    /// A reparameterised draw and its log-density; under an action mask (`weights`, from
    /// [`super::mask_weights`]) the masked components are zeroed and left out of the density.
    fn sample_masked(
        &self,
        obs: &Tensor,
        eps: &Tensor,
        weights: Option<&Tensor>,
    ) -> (Tensor, Tensor) {
        match weights {
            None => self.actor.sample(obs, eps),
            Some(w) => {
                let (a, logp) = self.actor.sample_per_component(obs, eps);
                (a * w, (logp * w).sum_dim_intlist(-1, false, Kind::Float))
            }
        }
    }

    /// Restores only the actor from `arrays` (exactly the names and shapes of
    /// [`Agent::actor_state`], e.g. a policy file's tensors); the rest of the agent is unchanged.
    pub fn load_actor_state(&mut self, arrays: &[NamedArray]) -> Result<(), AgentError> {
        super::restore_actor(prefixed_vars("actor", &self.actor_vs), arrays)
    }
}

impl StateTensors for Sac {
    fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut v = prefixed_vars("actor", &self.actor_vs);
        v.extend(self.critics.net_tensors());
        if self.alpha_opt.is_some() {
            v.push(("log_alpha".into(), self.log_alpha.shallow_clone()));
        }
        v.extend(self.actor_opt.state_tensors("adam.actor"));
        v.extend(self.critics.opt_tensors());
        if let Some(opt) = &self.alpha_opt {
            v.extend(opt.state_tensors("adam.alpha"));
        }
        if let Some(r) = &self.route {
            v.extend(r.critics.net_tensors());
            v.extend(r.critics.opt_tensors());
        }
        v
    }
    fn state_counters(&self) -> Vec<(String, u64)> {
        let mut c = vec![("adam.actor.step".into(), self.actor_opt.step_count())];
        c.extend(self.critics.counters());
        if let Some(opt) = &self.alpha_opt {
            c.push(("adam.alpha.step".into(), opt.step_count()));
        }
        if let Some(r) = &self.route {
            c.extend(r.critics.counters());
        }
        c
    }
    fn set_state_counters(&mut self, values: &[u64]) {
        let mut it = values.iter().copied();
        let mut next = || it.next().expect("one value per counter");
        self.actor_opt.set_step_count(next());
        self.critics.set_counters(&mut next);
        if let Some(opt) = &mut self.alpha_opt {
            opt.set_step_count(next());
        }
        if let Some(r) = &mut self.route {
            r.critics.set_counters(&mut next);
        }
    }
}

impl Agent for Sac {
    fn algo(&self) -> Algo {
        Algo::Sac
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn act(&mut self, obs: &[f32], n: usize, explore: bool, rng: &mut Rng) -> Vec<f32> {
        if n == 0 {
            return Vec::new();
        }
        let o = slice_to_tensor(obs, n, self.obs_dim, self.device);
        let a = tch::no_grad(|| {
            if explore {
                self.actor
                    .sample(&o, &normal_noise(rng, n, self.act_dim, self.device))
                    .0
            } else {
                self.actor.deterministic(&o)
            }
        });
        tensor_to_vec(&a)
    }

    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateStats {
        let b = BatchTensors::new(
            batch,
            self.obs_dim,
            self.act_dim,
            self.cfg.action_mask.as_ref(),
            self.device,
        );
        let alpha = self.alpha();
        // 1. Critics.
        let (y, y_route) = self.critic_targets_of(&b, alpha, rng);
        let (mut critic_loss, mean_q) = self.critics.fit(&b, &y);
        if let (Some(r), Some(y)) = (&mut self.route, &y_route) {
            critic_loss += r.critics.fit(&b, y).0;
        }
        // 2. Actor, value and temperature, from one reparameterised draw. With a route head
        // the main pair's slope reaches only the other components and the route pair's only
        // the route components (each sees the rest of ã detached; the values are unchanged).
        let eps = normal_noise(rng, batch.n, self.act_dim, self.device);
        let (a_new, logp) = self.sample_masked(&b.obs, &eps, b.mask.as_ref().map(|m| &m.0));
        let (q_new, q_route) = match &self.route {
            None => (self.critics.min_q(&b.obs, &a_new), None),
            Some(r) => {
                let w = &r.weights;
                let held = a_new.detach();
                let a_main = &a_new * (w.neg() + 1.0) + &held * w;
                let a_route = &held * (w.neg() + 1.0) + &a_new * w;
                (
                    self.critics.min_q(&b.obs, &a_main),
                    Some(r.critics.min_q(&b.obs, &a_route)),
                )
            }
        };
        let actor_q = match &q_route {
            None => q_new.shallow_clone(),
            Some(q) => &q_new + q,
        };
        let actor_loss = (&logp * alpha - actor_q).mean(Kind::Float);
        let actor_loss = match &self.cfg.action_prior {
            // On the action the policy acts with, tanh(μ): the draw's spread is the entropy's.
            Some(p) => actor_loss + prior_penalty(p, &self.actor.deterministic(&b.obs)),
            None => actor_loss,
        };
        let actor_loss = self.actor_opt.minimize(&actor_loss);
        let logp = logp.detach();
        let mut value_loss = self
            .critics
            .fit_value(&b.obs, &q_new.detach(), &logp, alpha);
        if let (Some(r), Some(q)) = (&mut self.route, &q_route) {
            value_loss += r.critics.fit_value(&b.obs, &q.detach(), &logp, alpha);
        }
        if let Some(opt) = &mut self.alpha_opt {
            let gap = match &b.mask {
                None => logp + self.target_entropy,
                // Under a mask each row's target counts only its components in effect.
                Some((w, _)) => {
                    let per_component = self.target_entropy / self.act_dim as f64;
                    logp + w.sum_dim_intlist(-1, false, Kind::Float) * per_component
                }
            };
            let loss = -(&self.log_alpha * gap).mean(Kind::Float);
            opt.minimize(&loss);
        }
        // 3. Targets.
        self.critics.update_targets(self.cfg.tau);
        if let Some(r) = &self.route {
            r.critics.update_targets(self.cfg.tau);
        }
        UpdateStats {
            critic_loss,
            actor_loss,
            value_loss,
            alpha,
            mean_q,
        }
    }

    fn state(&self) -> Vec<NamedArray> {
        collect_state(self)
    }

    fn load_state(&mut self, arrays: &[NamedArray]) -> Result<(), AgentError> {
        restore_state(self, arrays)
    }

    fn actor_state(&self) -> Vec<NamedArray> {
        prefixed_vars("actor", &self.actor_vs)
            .iter()
            .map(|(n, t)| tensor_to_named(n, t))
            .collect()
    }
}

#[cfg(test)]
mod tests;
