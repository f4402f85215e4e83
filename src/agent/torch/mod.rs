//! The libtorch (`tch`) implementation of the paper's agents: [`Ddpg`] and [`Sac`].
//!
//! All learning math is f32 on the agent's device; [`Agent::act`] runs under `no_grad` and
//! returns CPU `Vec<f32>`. Every random draw (SAC's reparameterisation noise, the network
//! initialisation) comes from the project's [`Rng`], never from libtorch's generator, so a
//! seed gives the same agent on CPU and CUDA and a resumed run continues exactly.
//!
//! # State names ([`Agent::state`])
//! Each network has its own `VarStore`; a variable is `<net>.<var>` where `<var>` is its path
//! in the network (`l0.weight`, `l0.bias`, `l1.weight`, …; the SAC actor has
//! `trunk.l<i>.*`, `mean.*`, `log_std.*`), listed in this order, variables sorted by name:
//! - DDPG: `actor.*`, `actor_target.*`, `critic.*`, `critic_target.*`, then `adam.actor.*`,
//!   `adam.critic.*`;
//! - SAC: `actor.*`, `critic1.*`, `critic2.*`, then with the value network (`sac_value_network
//!   = true`, the paper's) `value.*`, `value_target.*`, or without it `critic1_target.*`,
//!   `critic2_target.*`; then `log_alpha` `[1]` (only with `auto_entropy`); then
//!   `adam.actor.*`, `adam.critic1.*`, `adam.critic2.*`, `adam.value.*` (with V),
//!   `adam.alpha.*` (with `auto_entropy`); with a route critic then the route pair's, each
//!   name prefixed `route.` (`route.critic1.*`, …, `adam.route.critic1.*`, …).
//!
//! An optimiser `adam.<opt>` holds `adam.<opt>.m.<var>` and `adam.<opt>.v.<var>` (the moments,
//! shaped like `<var>`; for the temperature `<var>` is `log_alpha`) and `adam.<opt>.step` `[4]`:
//! the step count as four 16-bit limbs, least significant first (`t = Σ limb_i · 2^{16 i}`),
//! each an exact small integer in f32. [`Agent::actor_state`] is the `actor.*` part alone.
//! [`Agent::load_state`] requires exactly these names with these shapes.

pub mod adam;
pub mod ddpg;
mod mask;
pub mod nets;
pub mod per_link;
pub mod sac;
mod sac_critics;

pub use ddpg::Ddpg;
pub(crate) use mask::{mask_weights, masked, prior_penalty};
pub use sac::Sac;

use super::config::ActionMask;
use super::{Agent, AgentConfig, AgentError, Algo, Batch, NamedArray};
use crate::model::rng::Rng;
use std::collections::HashMap;
use tch::{nn::VarStore, Device, Kind, Tensor};

/// Builds the agent `cfg.algo` for `obs_dim` inputs and `act_dim` outputs on `device`, after
/// validating `cfg`. The networks are initialised from `cfg.seed` (libtorch is seeded with it
/// as well, though nothing here draws from libtorch's generator).
pub fn build_agent(
    cfg: &AgentConfig,
    obs_dim: usize,
    act_dim: usize,
    device: Device,
) -> Result<Box<dyn Agent>, AgentError> {
    cfg.validate()?;
    if obs_dim == 0 || act_dim == 0 {
        return Err(AgentError::Config(format!(
            "obs_dim = {obs_dim}, act_dim = {act_dim}: both must be >= 1"
        )));
    }
    cfg.actor_shape.validate(obs_dim, act_dim)?;
    if let Some(m) = &cfg.action_mask {
        m.validate(obs_dim, act_dim)?;
    }
    if let Some(p) = &cfg.action_prior {
        p.validate(act_dim)?;
    }
    if let Some(r) = &cfg.route_critic {
        r.validate(act_dim)?;
    }
    tch::manual_seed(cfg.seed as i64);
    Ok(match cfg.algo {
        Algo::Ddpg => Box::new(Ddpg::new(cfg, obs_dim, act_dim, device)?),
        Algo::Sac => Box::new(Sac::new(cfg, obs_dim, act_dim, device)?),
    })
}

/// `auto` (CUDA if available, else CPU), `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(s: &str) -> Result<Device, AgentError> {
    let s = s.trim().to_ascii_lowercase();
    let cuda = |i: usize| {
        let n = tch::Cuda::device_count().max(0) as usize;
        if !tch::Cuda::is_available() || i >= n {
            Err(AgentError::Config(format!(
                "device {s:?} requested but {} (use --device cpu or auto)",
                if n == 0 {
                    "no CUDA device is available to libtorch".to_string()
                } else {
                    format!("only {n} CUDA device(s) exist")
                }
            )))
        } else {
            Ok(Device::Cuda(i))
        }
    };
    match s.as_str() {
        "auto" => Ok(Device::cuda_if_available()),
        "cpu" => Ok(Device::Cpu),
        "cuda" => cuda(0),
        _ => match s
            .strip_prefix("cuda:")
            .and_then(|i| i.parse::<usize>().ok())
        {
            Some(i) => cuda(i),
            None => Err(AgentError::Config(format!(
                "unknown device {s:?} (expected auto, cpu, cuda or cuda:N)"
            ))),
        },
    }
}

/// A CPU f32 copy of `t` as a [`NamedArray`].
pub fn tensor_to_named(name: &str, t: &Tensor) -> NamedArray {
    let shape = t.size().iter().map(|&d| d as usize).collect();
    NamedArray {
        name: name.to_string(),
        shape,
        data: tensor_to_vec(t),
    }
}

/// `a` as an f32 tensor on `device`; its data length must match its shape.
pub fn named_to_tensor(a: &NamedArray, device: Device) -> Result<Tensor, AgentError> {
    let numel: usize = a.shape.iter().product();
    if a.data.len() != numel {
        return Err(AgentError::ShapeMismatch {
            name: a.name.clone(),
            got: vec![a.data.len()],
            want: a.shape.clone(),
        });
    }
    let shape: Vec<i64> = a.shape.iter().map(|&d| d as i64).collect();
    Ok(Tensor::from_slice(&a.data)
        .view(shape.as_slice())
        .to_device(device))
}

/// The elements of `t` in row-major order, as CPU f32.
pub fn tensor_to_vec(t: &Tensor) -> Vec<f32> {
    let flat = t
        .detach()
        .to_device(Device::Cpu)
        .to_kind(Kind::Float)
        .contiguous()
        .view([-1]);
    Vec::<f32>::try_from(&flat).expect("a 1-D f32 tensor converts")
}

/// Row-major `data` as an `[rows, cols]` f32 tensor on `device`.
pub fn slice_to_tensor(data: &[f32], rows: usize, cols: usize, device: Device) -> Tensor {
    assert_eq!(
        data.len(),
        rows * cols,
        "tensor data length for [{rows}, {cols}]"
    );
    Tensor::from_slice(data)
        .view([rows as i64, cols as i64])
        .to_device(device)
}

/// `[n, d]` standard normals drawn from `rng`, row-major.
pub(crate) fn normal_noise(rng: &mut Rng, n: usize, d: usize, device: Device) -> Tensor {
    let v: Vec<f32> = (0..n * d).map(|_| rng.normal() as f32).collect();
    slice_to_tensor(&v, n, d, device)
}

/// The bootstrapped target `y = r + γ(1 − done)·next` (all `[n]`).
pub fn td_target(rew: &Tensor, done: &Tensor, next: &Tensor, gamma: f64) -> Tensor {
    rew + (done.neg() + 1.0) * next * gamma
}

/// A network's variables sorted by name (shallow clones).
pub(crate) fn sorted_vars(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// [`sorted_vars`] with each name prefixed `<prefix>.`.
pub(crate) fn prefixed_vars(prefix: &str, vs: &VarStore) -> Vec<(String, Tensor)> {
    sorted_vars(vs)
        .into_iter()
        .map(|(n, t)| (format!("{prefix}.{n}"), t))
        .collect()
}

/// θ' ← τθ + (1 − τ)θ' for every variable of `target`.
pub(crate) fn soft_update(target: &VarStore, online: &VarStore, tau: f64) {
    let src = online.variables();
    tch::no_grad(|| {
        for (name, mut t) in target.variables() {
            let o = src
                .get(&name)
                .expect("target and online networks have the same variables");
            let _ = t.lerp_(o, tau);
        }
    });
}

/// A target network equal to its online one, excluded from gradients.
pub(crate) fn make_target(target: &mut VarStore, online: &VarStore) {
    target
        .copy(online)
        .expect("target and online networks have the same variables");
    target.freeze();
}

/// A mini-batch on the agent's device.
pub(crate) struct BatchTensors {
    pub obs: Tensor,
    /// The stored actions, with the components an [`ActionMask`] turns off zeroed.
    pub act: Tensor,
    pub rew: Tensor,
    /// The route reward `[n]`, where the batch carries one.
    pub rew_route: Option<Tensor>,
    pub next_obs: Tensor,
    pub done: Tensor,
    /// [`mask_weights`] of `obs` and of `next_obs`, under an [`ActionMask`].
    pub mask: Option<(Tensor, Tensor)>,
}

impl BatchTensors {
    pub fn new(
        b: &Batch,
        obs_dim: usize,
        act_dim: usize,
        mask: Option<&ActionMask>,
        device: Device,
    ) -> Self {
        assert!(b.n > 0, "empty batch");
        assert_eq!(b.rew.len(), b.n, "batch rew length");
        assert_eq!(b.done.len(), b.n, "batch done length");
        assert!(
            b.rew_route.is_empty() || b.rew_route.len() == b.n,
            "batch rew_route length"
        );
        let obs = slice_to_tensor(&b.obs, b.n, obs_dim, device);
        let next_obs = slice_to_tensor(&b.next_obs, b.n, obs_dim, device);
        let mask = mask.map(|m| {
            (
                mask_weights(m, &obs, act_dim),
                mask_weights(m, &next_obs, act_dim),
            )
        });
        let act = slice_to_tensor(&b.act, b.n, act_dim, device);
        BatchTensors {
            act: masked(&act, mask.as_ref().map(|m| &m.0)),
            obs,
            rew: Tensor::from_slice(&b.rew).to_device(device),
            rew_route: (!b.rew_route.is_empty())
                .then(|| Tensor::from_slice(&b.rew_route).to_device(device)),
            next_obs,
            done: Tensor::from_slice(&b.done).to_device(device),
            mask,
        }
    }
}

/// A step counter as four exact 16-bit limbs, least significant first.
pub fn encode_counter(t: u64) -> Vec<f32> {
    (0..4).map(|i| ((t >> (16 * i)) & 0xFFFF) as f32).collect()
}

/// Inverse of [`encode_counter`]; rejects limbs that are not integers in [0, 65535].
pub fn decode_counter(a: &NamedArray) -> Result<u64, AgentError> {
    let mut t = 0u64;
    for (i, &x) in a.data.iter().enumerate() {
        if !(x.fract() == 0.0 && (0.0..=65535.0).contains(&x)) {
            return Err(AgentError::Config(format!(
                "checkpoint tensor {:?} is not a step counter (limb {i} = {x}, expected an integer in [0, 65535])",
                a.name
            )));
        }
        t |= (x as u64) << (16 * i);
    }
    Ok(t)
}

/// How an agent exposes its state to [`collect_state`] / [`restore_state`].
pub(crate) trait StateTensors {
    /// Every state tensor in [`Agent::state`] order (shallow clones, so writes restore).
    fn state_tensors(&self) -> Vec<(String, Tensor)>;
    /// Exact counters (optimiser steps), saved with [`encode_counter`].
    fn state_counters(&self) -> Vec<(String, u64)>;
    fn set_state_counters(&mut self, values: &[u64]);
}

pub(crate) fn collect_state(a: &impl StateTensors) -> Vec<NamedArray> {
    let mut out: Vec<NamedArray> = a
        .state_tensors()
        .iter()
        .map(|(n, t)| tensor_to_named(n, t))
        .collect();
    for (name, t) in a.state_counters() {
        out.push(NamedArray {
            name,
            shape: vec![4],
            data: encode_counter(t),
        });
    }
    out
}

/// Checks `arrays` against the agent's layout (every name present, right shape, no extras),
/// then — only if all is well — writes them into the agent.
pub(crate) fn restore_state(
    a: &mut impl StateTensors,
    arrays: &[NamedArray],
) -> Result<(), AgentError> {
    let mut by_name: HashMap<&str, &NamedArray> = HashMap::with_capacity(arrays.len());
    for x in arrays {
        if by_name.insert(x.name.as_str(), x).is_some() {
            return Err(AgentError::UnexpectedTensor(x.name.clone()));
        }
    }
    let tensors = a.state_tensors();
    let counters = a.state_counters();
    let expected: Vec<(&str, Vec<usize>)> = tensors
        .iter()
        .map(|(n, t)| (n.as_str(), t.size().iter().map(|&d| d as usize).collect()))
        .chain(counters.iter().map(|(n, _)| (n.as_str(), vec![4])))
        .collect();
    for (name, want) in &expected {
        let got = by_name
            .get(name)
            .ok_or_else(|| AgentError::MissingTensor(name.to_string()))?;
        if &got.shape != want {
            return Err(AgentError::ShapeMismatch {
                name: name.to_string(),
                got: got.shape.clone(),
                want: want.clone(),
            });
        }
        if got.data.len() != want.iter().product::<usize>() {
            return Err(AgentError::ShapeMismatch {
                name: name.to_string(),
                got: vec![got.data.len()],
                want: want.clone(),
            });
        }
    }
    if expected.len() != by_name.len() {
        let known: std::collections::HashSet<&str> = expected.iter().map(|(n, _)| *n).collect();
        let mut extra: Vec<&str> = by_name
            .keys()
            .copied()
            .filter(|n| !known.contains(n))
            .collect();
        extra.sort_unstable();
        return Err(AgentError::UnexpectedTensor(extra[0].to_string()));
    }
    let steps = counters
        .iter()
        .map(|(n, _)| decode_counter(by_name[n.as_str()]))
        .collect::<Result<Vec<u64>, _>>()?;
    for (name, mut t) in tensors {
        let src = named_to_tensor(by_name[name.as_str()], t.device())?;
        tch::no_grad(|| t.f_copy_(&src))
            .map_err(|e| AgentError::Torch(format!("restoring {name:?}: {e}")))?;
    }
    a.set_state_counters(&steps);
    Ok(())
}

/// Restores only the `actor.*` tensors of an agent (what a policy file holds), with the same
/// checks as [`restore_state`]: exactly the actor's names and shapes.
pub(crate) fn restore_actor(
    actor: Vec<(String, Tensor)>,
    arrays: &[NamedArray],
) -> Result<(), AgentError> {
    struct ActorOnly(Vec<(String, Tensor)>);
    impl StateTensors for ActorOnly {
        fn state_tensors(&self) -> Vec<(String, Tensor)> {
            self.0
                .iter()
                .map(|(n, t)| (n.clone(), t.shallow_clone()))
                .collect()
        }
        fn state_counters(&self) -> Vec<(String, u64)> {
            Vec::new()
        }
        fn set_state_counters(&mut self, _: &[u64]) {}
    }
    restore_state(&mut ActorOnly(actor), arrays)
}

/// Shared fixtures for the agents' tests.
#[cfg(test)]
pub(crate) mod test_util;

#[cfg(test)]
mod tests;
