//! A trained actor behind the one [`Policy`] trait: policy files and TorchScript modules.
//!
//! [`LearnedPolicy`] encodes the BS's observation exactly as in training
//! ([`crate::policy::encoding`]), runs the actor (DDPG: `tanh(MLP(s))`; SAC: `tanh(μ(s))`, the
//! deterministic action), and decodes with the masked argmax and greedy RB matching, so the
//! simulator and the server use a trained policy the way it was trained. On CPU a policy
//! file's actor runs in plain Rust ([`agdrp_mlp`]: a row's action independent of its
//! batch, and no libtorch call per decision); on CUDA, and for TorchScript, through libtorch.
//!
//! A TorchScript module (`*.pt`, e.g. a traced Stable-Baselines3 actor) is accepted for the
//! per-vehicle encoding under this contract (docs/POLICY_FORMAT.md): input `float32 [n, 30]`,
//! output `float32 [n, 5]` (N, E, S, W scores and an RB priority; any real values).

use super::policy_file::{PolicyFileError, PolicyMeta};
use super::spec::EncodingKind;
use super::torch::nets::{DeterministicActor, GaussianActor};
use crate::model::Network;
use crate::policy::decode::{
    decode_central, decode_per_vehicle, PerVehicleDecoding, RouteDecoding, RouteGuard,
};
use crate::policy::encoding::{active_rows, Encoder, PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM};
use crate::policy::slots::SlotLayout;
use crate::policy::{Action, Observation, Policy, PolicyError};
use crate::sim::Scenario;
use agdrp_mlp::Kernel;
use native::NativeNet;
use tch::{nn, CModule, Device, Kind, Tensor};
use thiserror::Error;

/// Why a learned policy could not be loaded.
#[derive(Debug, Error)]
pub enum LoadError {
    #[error(transparent)]
    File(#[from] PolicyFileError),
    #[error("{path}: {reason}")]
    Weights { path: String, reason: String },
    #[error("{path}: cannot load TorchScript module: {error}")]
    Script { path: String, error: String },
    #[error("{path}: this policy cannot act on the network: {clash}")]
    Network {
        path: String,
        clash: Box<crate::model::NetworkError>,
    },
    #[error("{path}: TorchScript module does not follow the per-vehicle contract (input [n, {PER_VEHICLE_OBS_DIM}] → output [n, {PER_VEHICLE_ACT_DIM}]): {reason}")]
    Contract { path: String, reason: String },
}

enum Net {
    Det(DeterministicActor),
    Gauss(GaussianActor),
    Script(CModule),
}

/// A learned policy ready to act.
pub struct LearnedPolicy {
    name: String,
    encoding: EncodingKind,
    obs_dim: usize,
    net: Net,
    /// Values per output row (`act_dim`: 5 per-vehicle; slots + 1 per-link).
    act_dim: usize,
    /// The same actor in plain Rust, used instead of `net` when set (policy files on CPU).
    native: Option<NativeNet>,
    _vs: Option<nn::VarStore>,
    device: Device,
    encoder: Encoder,
    decoding: PerVehicleDecoding,
    /// The file's metadata (None for TorchScript modules).
    pub meta: Option<PolicyMeta>,
    /// Set when the policy was trained on another scenario than the one it acts in.
    pub note: Option<String>,
}

/// The encoder a policy acting in `scenario` uses (the scenario's reward normalisers).
pub fn encoder_for(scenario: &Scenario, net: &Network) -> Encoder {
    Encoder::new(net, scenario.reward_scales(net))
}

impl LearnedPolicy {
    /// Runs the actor through libtorch even on CPU (benchmarks and cross-checks of the plain
    /// Rust forward pass; the actions agree to float rounding).
    pub fn use_libtorch(&mut self) {
        self.native = None;
    }

    /// What runs the actor: `native-avx2` / `native` (plain Rust on CPU) or `libtorch`.
    pub fn backend(&self) -> &'static str {
        match &self.native {
            Some(a) if a.kernel() == Kernel::Avx2 => "native-avx2",
            Some(_) => "native",
            None => "libtorch",
        }
    }

    /// [`agdrp_mlp::NativeActor::relu_zero_fractions`] on encoded rows, when a dense actor
    /// runs natively.
    pub fn relu_zero_fractions(&self, obs: &[f32], n: usize) -> Option<Vec<f64>> {
        self.native
            .as_ref()
            .filter(|_| obs.len() == n * self.obs_dim)
            .and_then(|a| a.relu_zero_fractions(obs, n))
    }

    /// Features per encoded row ([`Self::forward`]'s input width).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Values per output row.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Which candidate out-link each direction score is (`per-link`: the network's layout;
    /// else the compass).
    pub fn layout(&self) -> SlotLayout {
        self.decoding.layout
    }

    /// Which encoding the actor reads.
    pub fn encoding(&self) -> EncodingKind {
        self.encoding
    }

    /// How the per-vehicle direction outputs pick a next hop (the server decodes them itself).
    pub fn route_decoding(&self) -> RouteDecoding {
        self.decoding.route
    }

    /// The guard its residual decoding applies (from its file, or [`Self::set_route_guard`]).
    pub fn route_guard(&self) -> RouteGuard {
        self.decoding.guard
    }

    /// Overrides the file's route guard (`evaluate --route-guard`): a deployment choice that
    /// needs no retraining, since the base router's hop is always admitted. Refused for a
    /// policy without a residual per-vehicle decoding, where it would mean nothing.
    pub fn set_route_guard(&mut self, guard: RouteGuard) -> Result<(), String> {
        if !self.encoding.is_per_cv() || !self.route_decoding().is_residual() {
            return Err(format!(
                "--route-guard {guard}: {} decodes its next hops by {} (a route guard needs a residual per-vehicle or per-link decoding)",
                self.name,
                match self.encoding {
                    EncodingKind::Central => "the central encoding".to_owned(),
                    _ => self.route_decoding().to_string(),
                }
            ));
        }
        self.decoding.guard = guard;
        Ok(())
    }

    /// The algorithm that trained it (`sac`, `ddpg`), or `torchscript` for a module.
    pub fn algorithm(&self) -> String {
        match &self.meta {
            Some(m) => m.algo.as_str().to_owned(),
            None => "torchscript".to_owned(),
        }
    }

    /// Runs the actor on `n` encoded rows of its encoding (row-major `[n, obs_dim]`), giving
    /// `[n, act_dim]` row-major. The server batches concurrent next hops through this.
    pub fn forward(&self, obs: &[f32], n: usize) -> Result<Vec<f32>, PolicyError> {
        if obs.len() != n * self.obs_dim {
            return Err(PolicyError::Failed {
                policy: self.name.clone(),
                reason: format!(
                    "{} inputs for {n} rows of {} features",
                    obs.len(),
                    self.obs_dim
                ),
            });
        }
        if let Some(a) = &self.native {
            return Ok(a.forward(obs, n));
        }
        let x = Tensor::from_slice(obs)
            .view([n as i64, self.obs_dim as i64])
            .to_device(self.device);
        let y = tch::no_grad(|| match &self.net {
            Net::Det(a) => Ok(a.forward(&x)),
            Net::Gauss(a) => Ok(a.deterministic(&x)),
            Net::Script(m) => m.forward_ts(&[x]),
        })
        .map_err(|e| PolicyError::Failed {
            policy: self.name.clone(),
            reason: e.to_string(),
        })?;
        let y = y.to_kind(Kind::Float).to_device(Device::Cpu).flatten(0, -1);
        Vec::<f32>::try_from(&y).map_err(|e| PolicyError::Failed {
            policy: self.name.clone(),
            reason: e.to_string(),
        })
    }
}

impl Policy for LearnedPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn act_into(&mut self, obs: &Observation<'_>, action: &mut Action) -> Result<(), PolicyError> {
        self.encoder.refresh(obs);
        match self.encoding {
            EncodingKind::PerVehicle | EncodingKind::PerLink => {
                let (rows, waiting) = active_rows(obs);
                if rows.is_empty() {
                    action.clear();
                    return Ok(());
                }
                let od = self.obs_dim;
                let mut x = vec![0f32; rows.len() * od];
                let mut slots = Vec::new();
                for (i, (v, w)) in rows.iter().zip(&waiting).enumerate() {
                    let row = &mut x[i * od..(i + 1) * od];
                    match self.encoding {
                        EncodingKind::PerLink => self.encoder.per_link(
                            obs,
                            *v,
                            *w,
                            self.decoding.layout,
                            &mut slots,
                            row,
                        ),
                        _ => self.encoder.per_vehicle(obs, *v, *w, row),
                    }
                }
                let y = self.forward(&x, rows.len())?;
                if y.len() != rows.len() * self.act_dim {
                    return Err(PolicyError::Failed {
                        policy: self.name.clone(),
                        reason: format!(
                            "actor returned {} values for {} rows",
                            y.len(),
                            rows.len()
                        ),
                    });
                }
                decode_per_vehicle(
                    obs,
                    self.encoder.estimates(),
                    &rows,
                    &waiting,
                    &y,
                    &mut self.decoding,
                    action,
                );
            }
            EncodingKind::Central => {
                let mut x = vec![0f32; self.obs_dim];
                self.encoder.central(obs, &mut x);
                let y = self.forward(&x, 1)?;
                decode_central(obs, &y, action);
            }
        }
        Ok(())
    }
}

mod load;
mod native;

#[cfg(test)]
mod tests;
