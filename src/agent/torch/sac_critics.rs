//! SAC's critic pair — Q₁, Q₂ [1024, 512, 256] used through their minimum, their optimisers,
//! and what they bootstrap from (the paper's value network V with its target V', or twin
//! target critics Q'ᵢ in the value-free variant; Haarnoja et al. 2018a, 2018b).
//!
//! [`super::Sac`] holds one pair for the reward and, with a
//! [`crate::agent::RouteCritic`], a second one for the route reward (the reward without its AoI
//! terms). Both pairs are the same machinery on a different reward column, so it lives here
//! once. State names: the main pair's are the ones [`super`] documents (`critic1.*`, …,
//! `adam.value.*`); the route pair's carry the prefix `route.` (`route.critic1.*`,
//! `route.value_target.*`, `adam.route.critic1.*`, …).

use super::adam::Adam;
use super::nets::{Critic, ValueNet};
use super::{make_target, prefixed_vars, soft_update, sorted_vars, td_target, BatchTensors};
use crate::agent::AgentConfig;
use crate::model::rng::Rng;
use tch::{nn::VarStore, Device, Kind, Tensor};

/// What a critic pair bootstraps from.
enum Bootstrap {
    /// The paper's: V(s) and its target V'(s).
    Value {
        vs: VarStore,
        net: ValueNet,
        target_vs: VarStore,
        target: ValueNet,
        opt: Adam,
    },
    /// Value-free: target critics Q'₁, Q'₂.
    TwinTarget {
        vs: [VarStore; 2],
        nets: [Critic; 2],
    },
}

/// The RNG streams that initialise a pair: Q₁, Q₂, V.
pub(super) struct Streams {
    pub critics: [u64; 2],
    pub value: u64,
}

/// Q₁, Q₂, their optimisers and their bootstrap.
pub(super) struct CriticPair {
    /// `""` for the main pair, `"route."` for the route pair.
    prefix: &'static str,
    vs: [VarStore; 2],
    nets: [Critic; 2],
    opts: [Adam; 2],
    boot: Bootstrap,
}

impl CriticPair {
    pub fn new(
        cfg: &AgentConfig,
        obs_dim: usize,
        act_dim: usize,
        device: Device,
        prefix: &'static str,
        streams: Streams,
    ) -> Self {
        let clip = cfg.grad_clip_norm;
        let critic = |i: usize, vs: &VarStore| {
            Critic::new(
                &vs.root(),
                obs_dim,
                act_dim,
                &cfg.sac_critic_hidden,
                None,
                &mut Rng::new(cfg.seed, streams.critics[i]),
            )
        };
        let vs = [VarStore::new(device), VarStore::new(device)];
        let nets = [critic(0, &vs[0]), critic(1, &vs[1])];
        let opts = [0, 1].map(|i| Adam::new(sorted_vars(&vs[i]), cfg.critic_lr, clip));
        let boot = if cfg.sac_value_network {
            let value = |vs: &VarStore| {
                ValueNet::new(
                    &vs.root(),
                    obs_dim,
                    &cfg.sac_value_hidden,
                    &mut Rng::new(cfg.seed, streams.value),
                )
            };
            let value_vs = VarStore::new(device);
            let net = value(&value_vs);
            let mut target_vs = VarStore::new(device);
            let target = value(&target_vs);
            make_target(&mut target_vs, &value_vs);
            let opt = Adam::new(sorted_vars(&value_vs), cfg.value_lr, clip);
            Bootstrap::Value {
                vs: value_vs,
                net,
                target_vs,
                target,
                opt,
            }
        } else {
            let mut tvs = [VarStore::new(device), VarStore::new(device)];
            let tnets = [critic(0, &tvs[0]), critic(1, &tvs[1])];
            for (t, o) in tvs.iter_mut().zip(&vs) {
                make_target(t, o);
            }
            Bootstrap::TwinTarget {
                vs: tvs,
                nets: tnets,
            }
        };
        CriticPair {
            prefix,
            vs,
            nets,
            opts,
            boot,
        }
    }

    /// Whether this pair needs a next-state action draw ã' ~ π(·|s') for its target.
    pub fn needs_next_action(&self) -> bool {
        matches!(self.boot, Bootstrap::TwinTarget { .. })
    }

    /// The regression target for reward `rew` (no gradient): `r + γ(1 − done)·V'(s')`, or
    /// value-free `r + γ(1 − done)(min Q'ᵢ(s', ã') − φ log π(ã'|s'))` with `next = (ã', log π)`.
    pub fn target(
        &self,
        b: &BatchTensors,
        rew: &Tensor,
        next: Option<&(Tensor, Tensor)>,
        alpha: f64,
        gamma: f64,
    ) -> Tensor {
        tch::no_grad(|| match &self.boot {
            Bootstrap::Value { target, .. } => {
                td_target(rew, &b.done, &target.forward(&b.next_obs), gamma)
            }
            Bootstrap::TwinTarget { nets, .. } => {
                let (a2, logp2) = next.expect("a value-free target needs the next action draw");
                let (q1, q2) = (
                    nets[0].forward(&b.next_obs, a2),
                    nets[1].forward(&b.next_obs, a2),
                );
                super::sac::soft_q_target(rew, &b.done, &q1, &q2, logp2, alpha, gamma)
            }
        })
    }

    /// One step of each critic toward `y` on the batch's stored actions; returns the summed
    /// half losses and the batch's mean min Q before the step.
    pub fn fit(&mut self, b: &BatchTensors, y: &Tensor) -> (f64, f64) {
        let q = [0, 1].map(|i| self.nets[i].forward(&b.obs, &b.act));
        let mean_q = q[0].minimum(&q[1]).mean(Kind::Float).double_value(&[]);
        let mut loss = 0.0;
        for (opt, qi) in self.opts.iter_mut().zip(&q) {
            loss += 0.5 * opt.minimize(&(qi - y).square().mean(Kind::Float));
        }
        (loss, mean_q)
    }

    /// `min(Q₁(s, a), Q₂(s, a))`, differentiable in `a`.
    pub fn min_q(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        self.nets[0]
            .forward(obs, act)
            .minimum(&self.nets[1].forward(obs, act))
    }

    /// With the value network: one step of V toward `min Q − φ log π` (`q_new`, `logp`
    /// detached); 0 in the value-free variant.
    pub fn fit_value(&mut self, obs: &Tensor, q_new: &Tensor, logp: &Tensor, alpha: f64) -> f64 {
        match &mut self.boot {
            Bootstrap::Value { net, opt, .. } => {
                let v_target = q_new - logp * alpha;
                opt.minimize(&(net.forward(obs) - v_target).square().mean(Kind::Float))
            }
            Bootstrap::TwinTarget { .. } => 0.0,
        }
    }

    /// The soft update by τ of V' (or of Q'ᵢ).
    pub fn update_targets(&self, tau: f64) {
        match &self.boot {
            Bootstrap::Value { vs, target_vs, .. } => soft_update(target_vs, vs, tau),
            Bootstrap::TwinTarget { vs, .. } => {
                for (t, o) in vs.iter().zip(&self.vs) {
                    soft_update(t, o, tau);
                }
            }
        }
    }

    /// The pair's networks, in the documented order.
    pub fn net_tensors(&self) -> Vec<(String, Tensor)> {
        let p = self.prefix;
        let mut v = prefixed_vars(&format!("{p}critic1"), &self.vs[0]);
        v.extend(prefixed_vars(&format!("{p}critic2"), &self.vs[1]));
        match &self.boot {
            Bootstrap::Value { vs, target_vs, .. } => {
                v.extend(prefixed_vars(&format!("{p}value"), vs));
                v.extend(prefixed_vars(&format!("{p}value_target"), target_vs));
            }
            Bootstrap::TwinTarget { vs, .. } => {
                v.extend(prefixed_vars(&format!("{p}critic1_target"), &vs[0]));
                v.extend(prefixed_vars(&format!("{p}critic2_target"), &vs[1]));
            }
        }
        v
    }

    /// The pair's optimiser moments, in the documented order.
    pub fn opt_tensors(&self) -> Vec<(String, Tensor)> {
        let p = self.prefix;
        let mut v = self.opts[0].state_tensors(&format!("adam.{p}critic1"));
        v.extend(self.opts[1].state_tensors(&format!("adam.{p}critic2")));
        if let Bootstrap::Value { opt, .. } = &self.boot {
            v.extend(opt.state_tensors(&format!("adam.{p}value")));
        }
        v
    }

    /// The pair's optimiser step counters.
    pub fn counters(&self) -> Vec<(String, u64)> {
        let p = self.prefix;
        let mut c = vec![
            (format!("adam.{p}critic1.step"), self.opts[0].step_count()),
            (format!("adam.{p}critic2.step"), self.opts[1].step_count()),
        ];
        if let Bootstrap::Value { opt, .. } = &self.boot {
            c.push((format!("adam.{p}value.step"), opt.step_count()));
        }
        c
    }

    /// Sets the counters of [`CriticPair::counters`], in order, from `next`.
    pub fn set_counters(&mut self, next: &mut impl FnMut() -> u64) {
        self.opts[0].set_step_count(next());
        self.opts[1].set_step_count(next());
        if let Bootstrap::Value { opt, .. } = &mut self.boot {
            opt.set_step_count(next());
        }
    }
}
