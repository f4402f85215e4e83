//! Single-agent DDPG, paper §III-B (Lillicrap et al., "Continuous control with deep
//! reinforcement learning", ICLR 2016).
//!
//! Actor μ(s|θ^μ) = tanh(MLP) and critic Q(s, a|θ^Q), both [400, 300] by default (Table I), with
//! target copies μ', Q' hard-copied at construction. One update on a mini-batch of N_Tran:
//! 1. critic: `y = r + γ(1 − done)·Q'(s', μ'(s'))`, minimise `L = mean (y − Q(s, a))²`;
//! 2. actor (with the updated critic): minimise `−mean Q(s, μ(s))` — the deterministic policy
//!    gradient;
//! 3. soft target updates `θ' ← τθ + (1 − τ)θ'` for both networks.
//!
//! The output layers start in U(±3·10⁻³) (Lillicrap et al. §7). Exploration noise is the
//! caller's ([`crate::agent::noise`]): [`Agent::act`] always returns μ(s).

use super::adam::Adam;
use super::nets::{Critic, DeterministicActor};
use super::{
    collect_state, make_target, masked, prefixed_vars, prior_penalty, restore_state,
    slice_to_tensor, soft_update, td_target, tensor_to_named, tensor_to_vec, BatchTensors,
    StateTensors,
};
use crate::agent::{Agent, AgentConfig, AgentError, Algo, Batch, NamedArray, UpdateStats};
use crate::model::rng::Rng;
use tch::{nn::VarStore, Device, Kind, Tensor};

/// Output-layer init bound (Lillicrap et al. 2016, §7).
const FINAL_INIT: f64 = 3e-3;
const STREAM_ACTOR: u64 = 0xD0;
const STREAM_CRITIC: u64 = 0xD1;

/// The DDPG agent.
pub struct Ddpg {
    cfg: AgentConfig,
    obs_dim: usize,
    act_dim: usize,
    device: Device,
    actor_vs: VarStore,
    actor: DeterministicActor,
    actor_target_vs: VarStore,
    actor_target: DeterministicActor,
    critic_vs: VarStore,
    critic: Critic,
    critic_target_vs: VarStore,
    critic_target: Critic,
    actor_opt: Adam,
    critic_opt: Adam,
}

impl Ddpg {
    /// A fresh agent initialised from `cfg.seed` (the config is assumed validated).
    pub fn new(
        cfg: &AgentConfig,
        obs_dim: usize,
        act_dim: usize,
        device: Device,
    ) -> Result<Self, AgentError> {
        let actor_net = |vs: &VarStore| {
            let mut rng = Rng::new(cfg.seed, STREAM_ACTOR);
            DeterministicActor::with_shape(
                &vs.root(),
                cfg.actor_shape,
                obs_dim,
                &cfg.ddpg_actor_hidden,
                act_dim,
                Some(FINAL_INIT),
                &mut rng,
            )
        };
        let critic_net = |vs: &VarStore| {
            let mut rng = Rng::new(cfg.seed, STREAM_CRITIC);
            Critic::new(
                &vs.root(),
                obs_dim,
                act_dim,
                &cfg.ddpg_critic_hidden,
                Some(FINAL_INIT),
                &mut rng,
            )
        };
        let actor_vs = VarStore::new(device);
        let actor = actor_net(&actor_vs);
        let mut actor_target_vs = VarStore::new(device);
        let actor_target = actor_net(&actor_target_vs);
        make_target(&mut actor_target_vs, &actor_vs);
        let critic_vs = VarStore::new(device);
        let critic = critic_net(&critic_vs);
        let mut critic_target_vs = VarStore::new(device);
        let critic_target = critic_net(&critic_target_vs);
        make_target(&mut critic_target_vs, &critic_vs);
        let clip = cfg.grad_clip_norm;
        let actor_opt = Adam::new(super::sorted_vars(&actor_vs), cfg.actor_lr, clip);
        let critic_opt = Adam::new(super::sorted_vars(&critic_vs), cfg.critic_lr, clip);
        Ok(Ddpg {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            device,
            actor_vs,
            actor,
            actor_target_vs,
            actor_target,
            critic_vs,
            critic,
            critic_target_vs,
            critic_target,
            actor_opt,
            critic_opt,
        })
    }

    /// The critic target `y = r + γ(1 − done)·Q'(s', μ'(s'))` for a batch (no gradient).
    fn critic_target_of(&self, b: &BatchTensors) -> Tensor {
        tch::no_grad(|| {
            let a2 = masked(
                &self.actor_target.forward(&b.next_obs),
                b.mask.as_ref().map(|m| &m.1),
            );
            let next_q = self.critic_target.forward(&b.next_obs, &a2);
            td_target(&b.rew, &b.done, &next_q, self.cfg.gamma)
        })
    }
}

impl Ddpg {
    /// Restores only the actor from `arrays` (exactly the names and shapes of
    /// [`Agent::actor_state`], e.g. a policy file's tensors); the rest of the agent is unchanged.
    pub fn load_actor_state(&mut self, arrays: &[NamedArray]) -> Result<(), AgentError> {
        super::restore_actor(prefixed_vars("actor", &self.actor_vs), arrays)
    }
}

impl StateTensors for Ddpg {
    fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut v = prefixed_vars("actor", &self.actor_vs);
        v.extend(prefixed_vars("actor_target", &self.actor_target_vs));
        v.extend(prefixed_vars("critic", &self.critic_vs));
        v.extend(prefixed_vars("critic_target", &self.critic_target_vs));
        v.extend(self.actor_opt.state_tensors("adam.actor"));
        v.extend(self.critic_opt.state_tensors("adam.critic"));
        v
    }
    fn state_counters(&self) -> Vec<(String, u64)> {
        vec![
            ("adam.actor.step".into(), self.actor_opt.step_count()),
            ("adam.critic.step".into(), self.critic_opt.step_count()),
        ]
    }
    fn set_state_counters(&mut self, values: &[u64]) {
        self.actor_opt.set_step_count(values[0]);
        self.critic_opt.set_step_count(values[1]);
    }
}

impl Agent for Ddpg {
    fn algo(&self) -> Algo {
        Algo::Ddpg
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.act_dim
    }

    fn act(&mut self, obs: &[f32], n: usize, _explore: bool, _rng: &mut Rng) -> Vec<f32> {
        if n == 0 {
            return Vec::new();
        }
        let o = slice_to_tensor(obs, n, self.obs_dim, self.device);
        tensor_to_vec(&tch::no_grad(|| self.actor.forward(&o)))
    }

    fn update(&mut self, batch: &Batch, _rng: &mut Rng) -> UpdateStats {
        let b = BatchTensors::new(
            batch,
            self.obs_dim,
            self.act_dim,
            self.cfg.action_mask.as_ref(),
            self.device,
        );
        let y = self.critic_target_of(&b);
        let q = self.critic.forward(&b.obs, &b.act);
        let mean_q = q.mean(Kind::Float).double_value(&[]);
        let critic_loss = self
            .critic_opt
            .minimize(&(&q - y).square().mean(Kind::Float));
        let a = self.actor.forward(&b.obs);
        let a_new = masked(&a, b.mask.as_ref().map(|m| &m.0));
        let actor_loss = -self.critic.forward(&b.obs, &a_new).mean(Kind::Float);
        let actor_loss = match &self.cfg.action_prior {
            Some(p) => actor_loss + prior_penalty(p, &a),
            None => actor_loss,
        };
        let actor_loss = self.actor_opt.minimize(&actor_loss);
        soft_update(&self.critic_target_vs, &self.critic_vs, self.cfg.tau);
        soft_update(&self.actor_target_vs, &self.actor_vs, self.cfg.tau);
        UpdateStats {
            critic_loss,
            actor_loss,
            value_loss: 0.0,
            alpha: 0.0,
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
mod tests {
    use super::super::test_util::{
        bandit_batch, check_actor_load, check_exact_resume, check_load_errors, random_batch, tiny,
    };
    use super::*;

    fn tiny_ddpg() -> Ddpg {
        Ddpg::new(&tiny(Algo::Ddpg), 3, 2, Device::Cpu).unwrap()
    }

    #[test]
    fn the_actor_alone_loads_from_another_agents_actor_state() {
        check_actor_load(
            |seed| {
                Ddpg::new(
                    &AgentConfig {
                        seed,
                        ..tiny(Algo::Ddpg)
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
    fn ddpg_learns_a_one_step_bandit() {
        let cfg = AgentConfig {
            actor_lr: 1e-3,
            critic_lr: 3e-3,
            ddpg_actor_hidden: vec![32, 32],
            ddpg_critic_hidden: vec![64, 64],
            ..tiny(Algo::Ddpg)
        };
        let mut a = Ddpg::new(&cfg, 2, 1, Device::Cpu).unwrap();
        let mut rng = Rng::new(1, 0);
        for _ in 0..2000 {
            let b = bandit_batch(&mut rng, 64);
            a.update(&b, &mut rng);
        }
        let obs: Vec<f32> = (0..20).map(|_| rng.normal() as f32).collect();
        let act = a.act(&obs, 10, false, &mut rng);
        assert!(act.iter().all(|x| (x - 0.5).abs() < 0.15), "{act:?}");
    }

    #[test]
    fn targets_start_equal_and_move_toward_the_online_networks_by_tau() {
        let mut a = tiny_ddpg();
        let before = a.state();
        let get = |s: &[NamedArray], n: &str| s.iter().find(|x| x.name == n).unwrap().data.clone();
        assert_eq!(
            get(&before, "actor.l0.weight"),
            get(&before, "actor_target.l0.weight")
        );
        assert_eq!(
            get(&before, "critic.l2.bias"),
            get(&before, "critic_target.l2.bias")
        );
        let mut rng = Rng::new(2, 0);
        a.update(&random_batch(&mut rng, 16, 3, 2, 0.0), &mut rng);
        let after = a.state();
        let tau = a.cfg.tau as f32;
        for net in ["actor", "critic"] {
            for var in ["l0.weight", "l1.bias", "l2.weight"] {
                let old_t = get(&before, &format!("{net}_target.{var}"));
                let new_o = get(&after, &format!("{net}.{var}"));
                let new_t = get(&after, &format!("{net}_target.{var}"));
                assert_ne!(
                    new_o,
                    get(&before, &format!("{net}.{var}")),
                    "{net}.{var} learned"
                );
                for i in 0..old_t.len() {
                    let want = tau * new_o[i] + (1.0 - tau) * old_t[i];
                    assert!((new_t[i] - want).abs() < 1e-6, "{net}_target.{var}[{i}]");
                }
            }
        }
    }

    #[test]
    fn ddpg_resumes_exactly_from_its_state() {
        check_exact_resume(&tiny(Algo::Ddpg));
        check_exact_resume(&AgentConfig {
            grad_clip_norm: Some(0.1),
            ..tiny(Algo::Ddpg)
        });
    }

    #[test]
    fn ddpg_refuses_a_mismatched_state() {
        check_load_errors(&tiny(Algo::Ddpg));
        let names: Vec<String> = tiny_ddpg().state().into_iter().map(|x| x.name).collect();
        assert!(names.contains(&"critic_target.l0.weight".to_string()));
        assert!(names.contains(&"adam.critic.v.l2.bias".to_string()));
        assert!(names.contains(&"adam.actor.step".to_string()));
    }

    #[test]
    fn with_done_the_critic_target_is_the_reward() {
        let a = tiny_ddpg();
        let mut rng = Rng::new(3, 0);
        let batch = random_batch(&mut rng, 5, 3, 2, 1.0);
        let y =
            tensor_to_vec(&a.critic_target_of(&BatchTensors::new(&batch, 3, 2, None, Device::Cpu)));
        assert_eq!(y, batch.rew);
    }
}
