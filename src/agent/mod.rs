//! Learned policies: DDPG and SAC (paper §III), their replay buffer, and training.
//!
//! The traits and data here are backend-free (plain `f32` slices, the project's own RNG); the
//! libtorch implementation lives in [`torch`]. All randomness an agent uses — exploration noise,
//! SAC's reparameterisation noise, mini-batch sampling — is drawn from a
//! [`crate::model::rng::Rng`] the caller owns, so a run is reproducible from its seed and a
//! resumed run continues exactly (the RNG state is saved with the checkpoint).

pub mod checkpoint;
pub mod config;
pub mod evaluation;
pub mod learned;
pub mod noise;
pub mod policy_file;
pub mod replay;
pub mod run_dir;
pub mod select;
pub mod session;
pub mod spec;
pub mod torch;
pub mod train;

pub use config::{ActionPrior, AgentConfig, Algo, RouteCritic};

use crate::model::rng::Rng;
use thiserror::Error;

/// A mini-batch of transitions, row-major: `obs` is `[n, obs_dim]`, `act` `[n, act_dim]`,
/// `rew` and `done` `[n]` (`done` = 1.0 where the episode terminated after this transition:
/// the bootstrap term is masked there). `rew_route` is `[n]` — the reward without its AoI
/// terms, for an agent with a [`config::RouteCritic`] — or empty where the buffer keeps no
/// second reward.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    pub n: usize,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub rew: Vec<f32>,
    pub rew_route: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub done: Vec<f32>,
}

/// Losses and diagnostics of one gradient update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// The critics' summed half-MSE (with a SAC route critic, both pairs'; so is `value_loss`).
    pub critic_loss: f64,
    pub actor_loss: f64,
    /// SAC value-network loss (0 for DDPG and value-free SAC).
    pub value_loss: f64,
    /// SAC entropy temperature φ (0 for DDPG).
    pub alpha: f64,
    /// Mean Q of the batch under the online critic.
    pub mean_q: f64,
}

/// A named f32 array: how agent state crosses into checkpoints without naming a backend.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedArray {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Why an agent could not be built, loaded or run.
#[derive(Debug, Error)]
pub enum AgentError {
    #[error("checkpoint is missing tensor {0:?}")]
    MissingTensor(String),
    #[error("checkpoint tensor {name:?} has shape {got:?}, expected {want:?}")]
    ShapeMismatch {
        name: String,
        got: Vec<usize>,
        want: Vec<usize>,
    },
    #[error("checkpoint has unexpected tensor {0:?}")]
    UnexpectedTensor(String),
    #[error("invalid agent configuration: {0}")]
    Config(String),
    #[error("libtorch error: {0}")]
    Torch(String),
}

/// A continuous-action actor–critic agent with actions in `[-1, 1]^act_dim`.
pub trait Agent: Send {
    fn algo(&self) -> Algo;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Actions for `n` observations (`obs.len() == n·obs_dim`), row-major `[n, act_dim]`.
    /// `explore = false`: the deterministic action (DDPG: μ(s); SAC: tanh of the mean).
    /// `explore = true`: SAC samples from its policy with noise drawn from `rng`; DDPG returns
    /// μ(s) too — its exploration noise is added by the caller ([`noise`]).
    fn act(&mut self, obs: &[f32], n: usize, explore: bool, rng: &mut Rng) -> Vec<f32>;
    /// One gradient step on `batch` (its noise drawn from `rng`), then the soft target update.
    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateStats;
    /// Every tensor needed to continue training exactly: weights, targets, optimiser moments,
    /// entropy temperature, step counters. Names are stable across versions.
    fn state(&self) -> Vec<NamedArray>;
    /// Restores [`Agent::state`]; names and shapes must match this agent's configuration.
    fn load_state(&mut self, arrays: &[NamedArray]) -> Result<(), AgentError>;
    /// Only the actor's weights (what a policy file ships), names prefixed `actor.`.
    fn actor_state(&self) -> Vec<NamedArray>;
}
