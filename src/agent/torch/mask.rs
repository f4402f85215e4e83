//! [`ActionMask`] and [`ActionPrior`] on tensors: which action components count in which rows
//! of a batch, and the actor's pull of some components toward 0.
//!
//! The per-vehicle encoding's direction scores act only for a CV deciding a next hop; the
//! agents zero them elsewhere before every critic and leave them out of SAC's entropy terms
//! (config docs of [`ActionMask`]). Under the residual route decoding a direction score of 0
//! is the analytic router's choice; the prior pulls the scores there (config docs of
//! [`ActionPrior`]).

use crate::agent::config::{ActionMask, ActionPrior};
use tch::{Kind, Tensor};

/// An [`ActionMask`] as weights `[n, act_dim]` for observations `obs` `[n, obs_dim]`: 1 for a
/// component in effect, 0 for a masked component of a row whose flag feature is off.
pub(crate) fn mask_weights(m: &ActionMask, obs: &Tensor, act_dim: usize) -> Tensor {
    let on = obs
        .select(1, m.flag_feature as i64)
        .ge(0.5)
        .to_kind(Kind::Float)
        .unsqueeze(1);
    let mut cols = vec![0f32; act_dim];
    for &c in &m.components {
        cols[c] = 1.0;
    }
    let cols = Tensor::from_slice(&cols)
        .to_device(obs.device())
        .unsqueeze(0);
    (cols.neg() + 1.0) + cols * on
}

/// `x` with the masked components zeroed (`x` itself without a mask).
pub(crate) fn masked(x: &Tensor, weights: Option<&Tensor>) -> Tensor {
    match weights {
        Some(w) => x * w,
        None => x.shallow_clone(),
    }
}

/// The actor-loss term of `prior` for actions `a` `[n, act_dim]`: `weight · mean_rows Σ_c a_c²`
/// over every row (a scalar).
pub(crate) fn prior_penalty(prior: &ActionPrior, a: &Tensor) -> Tensor {
    let idx: Vec<i64> = prior.components.iter().map(|&c| c as i64).collect();
    let idx = Tensor::from_slice(&idx).to_device(a.device());
    a.index_select(1, &idx)
        .square()
        .sum_dim_intlist(-1, false, Kind::Float)
        .mean(Kind::Float)
        * prior.weight
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{random_batch, tiny};
    use super::*;
    use crate::agent::torch::build_agent;
    use crate::agent::{AgentConfig, Algo, Batch, NamedArray};
    use crate::model::rng::Rng;
    use tch::Device;

    /// Component 0 acts only where feature 0 is on (obs 3, act 2).
    fn cfg(algo: Algo) -> AgentConfig {
        AgentConfig {
            action_mask: Some(ActionMask {
                flag_feature: 0,
                components: vec![0],
            }),
            ..tiny(algo)
        }
    }

    /// A batch whose flag feature is `flag` in every state and next state.
    fn batch(flag: f32) -> Batch {
        let mut b = random_batch(&mut Rng::new(3, 0), 16, 3, 2, 0.0);
        for i in 0..16 {
            b.obs[i * 3] = flag;
            b.next_obs[i * 3] = flag;
        }
        b
    }

    /// The error `build_agent` refuses `cfg` with (obs 3, act 2).
    fn refusal(cfg: AgentConfig) -> String {
        build_agent(&cfg, 3, 2, Device::Cpu)
            .err()
            .expect("the config is refused")
            .to_string()
    }

    /// The agent's state after three updates on `b` from a fixed seed.
    fn trained(cfg: &AgentConfig, b: &Batch) -> Vec<NamedArray> {
        let mut a = build_agent(cfg, 3, 2, Device::Cpu).unwrap();
        let mut rng = Rng::new(5, 0);
        for _ in 0..3 {
            a.update(b, &mut rng);
        }
        a.state()
    }

    #[test]
    fn the_weights_zero_masked_components_only_where_the_flag_is_off() {
        let m = ActionMask {
            flag_feature: 1,
            components: vec![0, 2],
        };
        let obs = Tensor::from_slice(&[0.3f32, 0.0, 9.0, 1.0, 0.7, 0.0]).view([3, 2]);
        let w = Vec::<f32>::try_from(mask_weights(&m, &obs, 3).flatten(0, -1)).unwrap();
        assert_eq!(w, [0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn a_masked_component_of_an_idle_row_changes_no_update_and_its_head_learns_nothing() {
        for algo in [Algo::Sac, Algo::Ddpg] {
            let idle = batch(0.0);
            let mut other = idle.clone();
            for i in 0..16 {
                other.act[i * 2] = -other.act[i * 2];
            }
            let masked = trained(&cfg(algo), &idle);
            assert_eq!(masked, trained(&cfg(algo), &other), "{algo}");
            // Without the mask the stored component matters (the check above can fail).
            assert_ne!(
                trained(&tiny(algo), &idle),
                trained(&tiny(algo), &other),
                "{algo}"
            );
            // The output row of component 0 (SAC: mean and log σ heads) is untouched.
            let before = build_agent(&cfg(algo), 3, 2, Device::Cpu).unwrap().state();
            let mut heads = 0;
            for (b, a) in before.iter().zip(&masked) {
                let out_layer = b.name.starts_with("actor.") && b.shape.first() == Some(&2);
                if out_layer && !b.name.contains("target") {
                    let row = b.data.len() / 2;
                    assert_eq!(b.data[..row], a.data[..row], "{algo} {}", b.name);
                    assert_ne!(b.data[row..], a.data[row..], "{algo} {}", b.name);
                    heads += 1;
                }
            }
            assert_eq!(heads, if algo == Algo::Sac { 4 } else { 2 }, "{algo}");
        }
    }

    #[test]
    fn a_mask_whose_flag_is_on_everywhere_changes_nothing() {
        for algo in [Algo::Sac, Algo::Ddpg] {
            let on = batch(1.0);
            assert_eq!(
                trained(&cfg(algo), &on),
                trained(&tiny(algo), &on),
                "{algo}"
            );
        }
    }

    #[test]
    fn a_mask_that_does_not_fit_the_agent_is_refused_naming_the_field() {
        let bad = |m: ActionMask| {
            refusal(AgentConfig {
                action_mask: Some(m),
                ..tiny(Algo::Sac)
            })
        };
        let e = bad(ActionMask {
            flag_feature: 3,
            components: vec![0],
        });
        assert!(e.contains("action_mask.flag_feature"), "{e}");
        for components in [vec![2], vec![0, 0], vec![], vec![0, 1]] {
            let e = bad(ActionMask {
                flag_feature: 0,
                components,
            });
            assert!(e.contains("action_mask.components"), "{e}");
        }
    }

    #[test]
    fn the_prior_penalty_is_its_weight_times_the_row_mean_of_its_squared_components() {
        let p = ActionPrior {
            components: vec![0, 2],
            weight: 2.0,
        };
        let a = Tensor::from_slice(&[0.5f32, 1.0, -2.0, 0.0, 3.0, 1.0]).view([2, 3]);
        // Rows: 0.25 + 4 and 0 + 1; mean 2.625; times 2.
        let got = prior_penalty(&p, &a).double_value(&[]);
        assert!((got - 5.25).abs() < 1e-6, "{got}");
    }

    /// Mean |a_0|, |a_1| of the acting policy on `b`'s states after `n` updates on `b`.
    fn mean_abs_actions(cfg: &AgentConfig, b: &Batch, n: usize) -> [f32; 2] {
        let mut a = build_agent(cfg, 3, 2, Device::Cpu).unwrap();
        let mut rng = Rng::new(5, 0);
        for _ in 0..n {
            a.update(b, &mut rng);
        }
        let act = a.act(&b.obs, b.n, false, &mut rng);
        [0, 1].map(|c| (0..b.n).map(|i| act[i * 2 + c].abs()).sum::<f32>() / b.n as f32)
    }

    #[test]
    fn the_prior_pulls_its_component_of_the_acting_policy_toward_zero_and_not_the_other() {
        for algo in [Algo::Sac, Algo::Ddpg] {
            // Terminal rows whose reward grows with both components alike.
            let mut b = random_batch(&mut Rng::new(3, 0), 16, 3, 2, 1.0);
            for i in 0..16 {
                b.rew[i] = 20.0 * (b.act[i * 2] + b.act[i * 2 + 1]);
            }
            // Fast learning rates, so that 200 updates move the actor well away from 0.
            let free = AgentConfig {
                actor_lr: 3e-3,
                critic_lr: 3e-3,
                ..tiny(algo)
            };
            let pulled = AgentConfig {
                action_prior: Some(ActionPrior {
                    components: vec![0],
                    weight: 200.0,
                }),
                ..free.clone()
            };
            let [free0, free1] = mean_abs_actions(&free, &b, 200);
            let [pulled0, pulled1] = mean_abs_actions(&pulled, &b, 200);
            // The critic alone drives both to the bound; the pull (slope 2·200·a against the
            // critic's 20) holds a_0 near 0 and leaves a_1 alone.
            assert!(free0 > 0.8 && free1 > 0.8, "{algo}: {free0} {free1}");
            assert!(pulled0 < 0.1, "{algo}: a_0 {pulled0}");
            assert!(pulled1 > 0.8, "{algo}: a_1 {pulled1}");
        }
    }

    #[test]
    fn a_prior_that_does_not_fit_the_agent_is_refused_naming_the_field() {
        let bad = |p: ActionPrior| {
            refusal(AgentConfig {
                action_prior: Some(p),
                ..tiny(Algo::Ddpg)
            })
        };
        for weight in [0.0, -1.0, f64::NAN] {
            let e = bad(ActionPrior {
                components: vec![0],
                weight,
            });
            assert!(e.contains("action_prior.weight"), "{e}");
        }
        for components in [vec![2], vec![0, 0], vec![]] {
            let e = bad(ActionPrior {
                components,
                weight: 1.0,
            });
            assert!(e.contains("action_prior.components"), "{e}");
        }
    }
}
