//! Agent hyper-parameters: [`AgentConfig`], whose defaults are the paper's Table I.
//!
//! Table I fixes the replay size (10⁶), mini-batch (32), γ = 0.9, τ = 0.01 and the hidden
//! layers (SAC actor [1024, 512], critics [1024, 512, 256], value [256, 256]; DDPG actor and
//! critic [400, 300]). The paper does not give learning rates, the entropy-temperature schedule
//! or the exploration noise; the defaults for those are the usual ones (3·10⁻⁴ everywhere,
//! automatic entropy tuning with target −|A|, Ornstein–Uhlenbeck σ = 0.2, θ = 0.15 as in
//! Lillicrap et al. 2016). Every field has a default, so a TOML/JSON file names only what it
//! changes; unknown fields are rejected so a typo is not silently ignored.

use super::AgentError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

mod heads;

pub use heads::{ActionMask, ActionPrior, ActorShape, RouteCritic};

/// Which learning algorithm (paper §III).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Soft actor–critic (Haarnoja et al. 2018), the paper's best performer.
    #[default]
    Sac,
    /// Deep deterministic policy gradient (Lillicrap et al. 2016).
    Ddpg,
}

impl Algo {
    /// The lower-case name used on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Algo::Sac => "sac",
            Algo::Ddpg => "ddpg",
        }
    }
}

impl fmt::Display for Algo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Algo {
    type Err = AgentError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "sac" => Ok(Algo::Sac),
            "ddpg" => Ok(Algo::Ddpg),
            _ => Err(AgentError::Config(format!(
                "unknown algorithm {s:?} (expected \"sac\" or \"ddpg\")"
            ))),
        }
    }
}

/// The kind of DDPG exploration noise.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    /// Ornstein–Uhlenbeck, temporally correlated (Lillicrap et al. 2016).
    #[default]
    Ou,
    /// I.i.d. N(0, σ²) per action component.
    Gaussian,
}

/// DDPG exploration noise (see [`super::noise::NoiseProcess`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub kind: NoiseKind,
    /// Standard deviation of the driving noise (≥ 0).
    pub sigma: f64,
    /// OU mean-reversion rate (≥ 0; unused for Gaussian).
    pub theta: f64,
    /// OU time step (> 0; unused for Gaussian).
    pub dt: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            kind: NoiseKind::Ou,
            sigma: 0.2,
            theta: 0.15,
            dt: 1.0,
        }
    }
}

impl NoiseConfig {
    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), AgentError> {
        non_negative("noise.sigma", self.sigma)?;
        non_negative("noise.theta", self.theta)?;
        positive("noise.dt", self.dt)
    }
}

/// Everything that defines an agent and its training schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    pub algo: Algo,
    /// Seeds the network initialisation (the caller's [`crate::model::rng::Rng`] drives the
    /// rest).
    pub seed: u64,
    /// Discount factor γ ∈ [0, 1].
    pub gamma: f64,
    /// Soft target-update coefficient τ ∈ (0, 1].
    pub tau: f64,
    /// Mini-batch size N_Tran (≥ 1).
    pub batch_size: usize,
    /// Replay memory capacity in transitions (≥ 1).
    pub replay_capacity: usize,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// SAC value network V(s) learning rate.
    pub value_lr: f64,
    /// SAC entropy-temperature (log φ) learning rate.
    pub alpha_lr: f64,
    pub ddpg_actor_hidden: Vec<usize>,
    pub ddpg_critic_hidden: Vec<usize>,
    pub sac_actor_hidden: Vec<usize>,
    pub sac_critic_hidden: Vec<usize>,
    pub sac_value_hidden: Vec<usize>,
    /// `true`: the paper's SAC with a value network V and a target V (Haarnoja et al. 2018a);
    /// `false`: the value-free SAC (2018b) whose critic target uses twin target critics.
    pub sac_value_network: bool,
    /// Tune the entropy temperature φ automatically; `false` keeps φ = `init_alpha`.
    pub auto_entropy: bool,
    /// Initial (or, without auto tuning, fixed) entropy temperature φ > 0.
    pub init_alpha: f64,
    /// Target entropy ē for automatic tuning; `None` → −act_dim.
    pub target_entropy: Option<f64>,
    /// DDPG exploration noise.
    pub noise: NoiseConfig,
    /// Environment steps with uniformly random actions before learning starts.
    pub warmup_steps: u64,
    /// Gradient updates per environment step (≥ 1).
    pub updates_per_step: usize,
    /// Clip each network's global gradient norm to this value (> 0); `None` = no clipping.
    pub grad_clip_norm: Option<f64>,
    /// Action components that have an effect only in some states ([`ActionMask`]); `None`:
    /// every component always counts (the paper's formulation, and every run before it).
    pub action_mask: Option<ActionMask>,
    /// Pulls some action components toward 0 in the actor's loss ([`ActionPrior`]); `None`:
    /// the actor follows the critic alone (the paper's, and every run before it).
    pub action_prior: Option<ActionPrior>,
    /// SAC only: action components trained through a second critic pair that learns the
    /// reward without its AoI terms ([`RouteCritic`]); `None`: one critic pair for every
    /// component (the paper's, and every run before it).
    pub route_critic: Option<RouteCritic>,
    /// How the actor reads a row ([`ActorShape`]); dense unless the `per-link` encoding set it.
    #[serde(skip_serializing_if = "ActorShape::is_dense")]
    pub actor_shape: ActorShape,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            algo: Algo::Sac,
            seed: 0,
            gamma: 0.9,
            tau: 0.01,
            batch_size: 32,
            replay_capacity: 1_000_000,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            value_lr: 3e-4,
            alpha_lr: 3e-4,
            ddpg_actor_hidden: vec![400, 300],
            ddpg_critic_hidden: vec![400, 300],
            sac_actor_hidden: vec![1024, 512],
            sac_critic_hidden: vec![1024, 512, 256],
            sac_value_hidden: vec![256, 256],
            sac_value_network: true,
            auto_entropy: true,
            init_alpha: 0.2,
            target_entropy: None,
            noise: NoiseConfig::default(),
            warmup_steps: 1000,
            updates_per_step: 1,
            grad_clip_norm: None,
            action_mask: None,
            action_prior: None,
            route_critic: None,
            actor_shape: ActorShape::Dense,
        }
    }
}

impl AgentConfig {
    /// Table I of the paper (the same as [`Default`]) for `algo`.
    pub fn table_i(algo: Algo) -> Self {
        AgentConfig {
            algo,
            ..AgentConfig::default()
        }
    }

    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), AgentError> {
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(bad("gamma", self.gamma, "in [0, 1]"));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(bad("tau", self.tau, "in (0, 1]"));
        }
        if self.batch_size == 0 {
            return Err(bad("batch_size", 0, ">= 1"));
        }
        if self.replay_capacity == 0 {
            return Err(bad("replay_capacity", 0, ">= 1"));
        }
        if self.updates_per_step == 0 {
            return Err(bad("updates_per_step", 0, ">= 1"));
        }
        positive("actor_lr", self.actor_lr)?;
        positive("critic_lr", self.critic_lr)?;
        positive("value_lr", self.value_lr)?;
        positive("alpha_lr", self.alpha_lr)?;
        positive("init_alpha", self.init_alpha)?;
        for (name, h) in [
            ("ddpg_actor_hidden", &self.ddpg_actor_hidden),
            ("ddpg_critic_hidden", &self.ddpg_critic_hidden),
            ("sac_actor_hidden", &self.sac_actor_hidden),
            ("sac_critic_hidden", &self.sac_critic_hidden),
            ("sac_value_hidden", &self.sac_value_hidden),
        ] {
            if h.is_empty() || h.contains(&0) {
                return Err(AgentError::Config(format!(
                    "{name} = {h:?}: must list at least one layer, every size >= 1"
                )));
            }
        }
        if let Some(e) = self.target_entropy {
            if !e.is_finite() {
                return Err(bad("target_entropy", e, "finite"));
            }
        }
        if let Some(c) = self.grad_clip_norm {
            positive("grad_clip_norm", c)?;
        }
        if self.route_critic.is_some() && self.algo != Algo::Sac {
            return Err(AgentError::Config(format!(
                "route_critic is implemented for SAC only, not {}",
                self.algo
            )));
        }
        self.noise.validate()
    }

    /// The SAC target entropy ē for an action space of `act_dim` components.
    pub fn target_entropy_for(&self, act_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(act_dim as f64))
    }
}

fn bad(field: &str, value: impl fmt::Display, range: &str) -> AgentError {
    AgentError::Config(format!("{field} = {value}: must be {range}"))
}

fn positive(field: &str, v: f64) -> Result<(), AgentError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "finite and > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), AgentError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "finite and >= 0"))
    }
}

/// `components` (the config field `field`) are distinct indices below `act_dim`.
fn check_components(field: &str, components: &[usize], act_dim: usize) -> Result<(), AgentError> {
    let mut seen = vec![false; act_dim];
    for &c in components {
        if c >= act_dim || std::mem::replace(&mut seen[c], true) {
            return Err(AgentError::Config(format!(
                "{field} = {components:?}: each must be distinct and < act_dim = {act_dim}"
            )));
        }
    }
    Ok(())
}

/// [`check_components`], and at least one but not all of the `act_dim` components.
fn check_some_not_all(field: &str, components: &[usize], act_dim: usize) -> Result<(), AgentError> {
    check_components(field, components, act_dim)?;
    if components.is_empty() || components.len() == act_dim {
        return Err(AgentError::Config(format!(
            "{field} = {components:?}: must name at least one and not all {act_dim} components"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
