//! A trained actor behind the one [`Policy`] trait: policy files and TorchScript modules.
//!
//! [`LearnedPolicy`] encodes the BS's observation exactly as in training
//! ([`crate::policy::encoding`]), runs the actor (DDPG: `tanh(MLP(s))`; SAC: `tanh(μ(s))`, the
//! deterministic action), and decodes with the masked argmax and greedy RB matching, so the
//! simulator and the server use a trained policy the way it was trained.
//!
//! A TorchScript module (`*.pt`, e.g. a traced Stable-Baselines3 actor) is accepted for the
//! per-vehicle encoding under this contract (docs/POLICY_FORMAT.md): input `float32 [n, 30]`,
//! output `float32 [n, 5]` (N, E, S, W scores and an RB priority; any real values).

use super::policy_file::{ActorKind, PolicyFile, PolicyFileError, PolicyMeta};
use super::torch::nets::{DeterministicActor, GaussianActor};
use super::train::EncodingKind;
use crate::model::rng::Rng;
use crate::model::Network;
use crate::policy::encoding::{
    active_rows, decode_central, decode_per_vehicle, Encoder, PerVehicleDecoding, RbDecoding,
    PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM,
};
use crate::policy::route_decoding::RouteDecoding;
use crate::policy::route_guard::RouteGuard;
use crate::policy::{Action, Observation, Policy, PolicyError};
use crate::sim::Scenario;
use std::path::Path;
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
    Encoder::new(
        net,
        scenario
            .reward
            .time_scale_s
            .unwrap_or_else(|| net.mean_free_flow_s()),
        scenario
            .reward
            .aoi_scale_slots
            .unwrap_or(scenario.fleet.vehicles as f64 / scenario.radio.rbs as f64),
    )
}

impl LearnedPolicy {
    /// Loads a policy file (`.safetensors`) or TorchScript module (`.pt`) to act in `scenario`.
    pub fn load(
        path: &Path,
        scenario: &Scenario,
        net: &Network,
        device: Device,
    ) -> Result<Self, LoadError> {
        if path.extension().is_some_and(|e| e == "pt") {
            return Self::load_script(path, scenario, net, device);
        }
        let file = PolicyFile::load(path)?;
        let sha = super::policy_file::scenario_sha256(scenario);
        let note = file.fits(path, scenario, &sha, net)?;
        let mut p = Self::from_file(&file, path, scenario, net, device)?;
        p.note = note;
        Ok(p)
    }

    /// A policy from a policy file already in memory (`path` names it in errors): what a
    /// training run's checkpoint selection evaluates without a round trip through the disk.
    /// Checks the actor's shapes, not whether it was trained on `scenario` (`note` is `None`).
    pub fn from_file(
        file: &PolicyFile,
        path: &Path,
        scenario: &Scenario,
        net: &Network,
        device: Device,
    ) -> Result<Self, LoadError> {
        let m = &file.meta;
        let (od, ad) = match m.encoding {
            EncodingKind::PerVehicle => (PER_VEHICLE_OBS_DIM, PER_VEHICLE_ACT_DIM),
            EncodingKind::Central => (
                Encoder::central_obs_dim(scenario.fleet.vehicles, net),
                Encoder::central_act_dim(scenario.fleet.vehicles, scenario.radio.rbs),
            ),
        };
        let bad = |reason: String| LoadError::Weights {
            path: path.display().to_string(),
            reason,
        };
        if (m.obs_dim, m.act_dim) != (od, ad) {
            return Err(bad(format!(
                "declares obs/act dims {}/{}, the {} encoding needs {od}/{ad}",
                m.obs_dim,
                m.act_dim,
                m.encoding.name()
            )));
        }
        let vs = nn::VarStore::new(device);
        let mut rng = Rng::new(0, 0);
        let netw = match m.actor {
            ActorKind::Deterministic => Net::Det(DeterministicActor::new(
                &vs.root(),
                od,
                &m.hidden,
                ad,
                None,
                &mut rng,
            )),
            ActorKind::SquashedGaussian => {
                Net::Gauss(GaussianActor::new(&vs.root(), od, &m.hidden, ad, &mut rng))
            }
        };
        let vars = vs.variables();
        if vars.len() != file.arrays.len() {
            return Err(bad(format!(
                "has {} actor tensors, a {:?} actor with hidden {:?} has {}",
                file.arrays.len(),
                m.actor,
                m.hidden,
                vars.len()
            )));
        }
        tch::no_grad(|| -> Result<(), LoadError> {
            for a in &file.arrays {
                let name = a.name.strip_prefix("actor.").unwrap_or(&a.name);
                let mut var = vars
                    .get(name)
                    .ok_or_else(|| bad(format!("unexpected tensor {:?}", a.name)))?
                    .shallow_clone();
                let want: Vec<usize> = var.size().iter().map(|&d| d as usize).collect();
                if want != a.shape {
                    return Err(bad(format!(
                        "tensor {:?} has shape {:?}, expected {want:?}",
                        a.name, a.shape
                    )));
                }
                let src = Tensor::from_slice(&a.data)
                    .view(var.size().as_slice())
                    .to_device(device);
                var.copy_(&src);
            }
            Ok(())
        })?;
        let name = format!("{}-{}-{}", m.algo, m.objective.name(), m.encoding.name());
        Ok(LearnedPolicy {
            name,
            encoding: m.encoding,
            obs_dim: od,
            net: netw,
            _vs: Some(vs),
            device,
            encoder: encoder_for(scenario, net),
            decoding: PerVehicleDecoding::new(m.rb_decoding, m.route_decoding)
                .with_route_guard(m.route_guard),
            meta: Some(file.meta.clone()),
            note: None,
        })
    }

    fn load_script(
        path: &Path,
        scenario: &Scenario,
        net: &Network,
        device: Device,
    ) -> Result<Self, LoadError> {
        let p = path.display().to_string();
        let mut m = CModule::load_on_device(path, device).map_err(|e| LoadError::Script {
            path: p.clone(),
            error: e.to_string(),
        })?;
        m.set_eval();
        let probe = Tensor::zeros([2, PER_VEHICLE_OBS_DIM as i64], (Kind::Float, device));
        let out = tch::no_grad(|| m.forward_ts(&[probe])).map_err(|e| LoadError::Contract {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        if out.size() != [2, PER_VEHICLE_ACT_DIM as i64] {
            return Err(LoadError::Contract {
                path: p,
                reason: format!("a [2, {PER_VEHICLE_OBS_DIM}] input gave {:?}", out.size()),
            });
        }
        Ok(LearnedPolicy {
            name: format!(
                "torchscript:{}",
                path.file_name()
                    .map(|f| f.to_string_lossy())
                    .unwrap_or_default()
            ),
            encoding: EncodingKind::PerVehicle,
            obs_dim: PER_VEHICLE_OBS_DIM,
            net: Net::Script(m),
            _vs: None,
            device,
            encoder: encoder_for(scenario, net),
            decoding: PerVehicleDecoding::new(RbDecoding::Priority, RouteDecoding::Argmax),
            meta: None,
            note: None,
        })
    }

    /// Which encoding the actor reads.
    pub fn encoding(&self) -> EncodingKind {
        self.encoding
    }

    /// How the per-vehicle direction outputs pick a next hop (the server decodes them itself).
    pub fn route_decoding(&self) -> RouteDecoding {
        self.decoding.route.kind()
    }

    /// The guard its residual decoding applies (from its file, or [`Self::set_route_guard`]).
    pub fn route_guard(&self) -> RouteGuard {
        self.decoding.route.guard()
    }

    /// Overrides the file's route guard (`evaluate --route-guard`): a deployment choice that
    /// needs no retraining, since the base router's hop is always admitted. Refused for a
    /// policy without a residual per-vehicle decoding, where it would mean nothing.
    pub fn set_route_guard(&mut self, guard: RouteGuard) -> Result<(), String> {
        if self.encoding != EncodingKind::PerVehicle || !self.route_decoding().is_residual() {
            return Err(format!(
                "--route-guard {guard}: {} decodes its next hops by {} (a route guard needs a residual per-vehicle decoding)",
                self.name,
                match self.encoding {
                    EncodingKind::PerVehicle => self.route_decoding().to_string(),
                    EncodingKind::Central => "the central encoding".to_owned(),
                }
            ));
        }
        self.decoding.route.set_guard(guard);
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
            EncodingKind::PerVehicle => {
                let (rows, waiting) = active_rows(obs);
                if rows.is_empty() {
                    action.clear();
                    return Ok(());
                }
                let mut x = vec![0f32; rows.len() * PER_VEHICLE_OBS_DIM];
                for (i, (v, w)) in rows.iter().zip(&waiting).enumerate() {
                    self.encoder.per_vehicle(
                        obs,
                        *v,
                        *w,
                        &mut x[i * PER_VEHICLE_OBS_DIM..(i + 1) * PER_VEHICLE_OBS_DIM],
                    );
                }
                let y = self.forward(&x, rows.len())?;
                if y.len() != rows.len() * PER_VEHICLE_ACT_DIM {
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
