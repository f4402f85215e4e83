//! [`ActionMask`] on tensors: which action components count in which rows of a batch.
//!
//! The per-vehicle encoding's direction scores act only for a CV deciding a next hop; the
//! agents zero them elsewhere before every critic and leave them out of SAC's entropy terms
//! (config docs of [`ActionMask`]).

use crate::agent::config::ActionMask;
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
            let cfg = AgentConfig {
                action_mask: Some(m),
                ..tiny(Algo::Sac)
            };
            build_agent(&cfg, 3, 2, Device::Cpu)
                .err()
                .unwrap()
                .to_string()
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
}
