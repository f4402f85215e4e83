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

use super::policy_file::{ActorKind, PolicyFile, PolicyFileError, PolicyMeta};
use super::torch::nets::{DeterministicActor, GaussianActor};
use super::train::EncodingKind;
use crate::model::rng::Rng;
use crate::model::Network;
use crate::policy::decode::{
    decode_central, decode_per_vehicle, PerVehicleDecoding, RbDecoding, RouteDecoding, RouteGuard,
};
use crate::policy::encoding::{active_rows, Encoder, PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM};
use crate::policy::{Action, Observation, Policy, PolicyError};
use crate::sim::Scenario;
use agdrp_mlp::{Kernel, NativeActor};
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
    /// The same actor in plain Rust, used instead of `net` when set (policy files on CPU).
    native: Option<NativeActor>,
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
        let native = match device {
            Device::Cpu => Some(native_actor(file).map_err(bad)?),
            _ => None,
        };
        Ok(LearnedPolicy {
            name,
            encoding: m.encoding,
            obs_dim: od,
            net: netw,
            native,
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
            native: None,
            _vs: None,
            device,
            encoder: encoder_for(scenario, net),
            decoding: PerVehicleDecoding::new(RbDecoding::Priority, RouteDecoding::Argmax),
            meta: None,
            note: None,
        })
    }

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

    /// [`NativeActor::relu_zero_fractions`] on encoded rows, when the actor runs natively.
    pub fn relu_zero_fractions(&self, obs: &[f32], n: usize) -> Option<Vec<f64>> {
        self.native
            .as_ref()
            .filter(|_| obs.len() == n * self.obs_dim)
            .map(|a| a.relu_zero_fractions(obs, n))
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

/// The file's actor as a [`NativeActor`]: its linear layers in forward order (DDPG `l0…lk`;
/// SAC `trunk.l0…` then `mean`, the log σ head being unused by the deterministic action).
fn native_actor(file: &PolicyFile) -> Result<NativeActor, String> {
    let m = &file.meta;
    let hidden = m.hidden.len();
    let names: Vec<String> = match m.actor {
        ActorKind::Deterministic => (0..=hidden).map(|i| format!("l{i}")).collect(),
        ActorKind::SquashedGaussian => (0..hidden)
            .map(|i| format!("trunk.l{i}"))
            .chain(["mean".to_owned()])
            .collect(),
    };
    let array = |name: String| {
        file.arrays
            .iter()
            .find(|a| a.name.strip_prefix("actor.").unwrap_or(&a.name) == name)
            .ok_or_else(|| format!("no tensor {name:?}"))
    };
    let mut layers = Vec::with_capacity(names.len());
    for n in names {
        let w = array(format!("{n}.weight"))?;
        let b = array(format!("{n}.bias"))?;
        layers.push((w.shape.as_slice(), w.data.as_slice(), b.data.as_slice()));
    }
    NativeActor::new(&layers)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::config::{AgentConfig, Algo};
    use crate::agent::run_dir::policy_file;
    use crate::agent::torch::build_agent;
    use crate::agent::train::{Objective, TrainConfig, Trainer};
    use crate::sim::{run_episode, Environment};

    /// A policy file of a freshly initialised `algo` actor (hidden [64, 48]) for `encoding`
    /// on a 12-CV scenario, and that scenario.
    fn fresh_file(algo: Algo, encoding: EncodingKind) -> (PolicyFile, Scenario) {
        let scenario = Scenario::from_toml(
            "name = \"t\"\n[fleet]\nvehicles = 12\n[radio]\nrbs = 3\n",
            Path::new("."),
        )
        .expect("scenario");
        let cfg = TrainConfig {
            objective: Objective::Agdrp,
            encoding,
            episodes: 1,
            steps_per_episode: 10,
            checkpoint_every: 1,
            vary_seed: false,
            scenario_sha256: String::new(),
            scenario: scenario.clone(),
            agent: AgentConfig {
                algo,
                ddpg_actor_hidden: vec![64, 48],
                sac_actor_hidden: vec![64, 48],
                ..AgentConfig::default()
            },
            progress_shaping: 1.0,
            progress_potential: crate::policy::potential::ProgressPotential::FreeFlow,
            idle_transitions_per_step: None,
            aoi_credit: 0.0,
            rb_decoding: RbDecoding::AoiWeighted,
            route_decoding: RouteDecoding::Argmax,
            route_guard: RouteGuard::None,
            select: None,
        };
        let env = Environment::new(scenario.clone()).expect("environment");
        let (od, ad) = encoding.dims(&env);
        let agent = build_agent(&cfg.agent, od, ad, Device::Cpu).expect("agent");
        let t = Trainer::new(cfg, agent).expect("trainer");
        (policy_file(&t), scenario)
    }

    #[test]
    fn on_cpu_a_policy_file_runs_natively_and_agrees_with_libtorch_to_rounding() {
        for algo in [Algo::Sac, Algo::Ddpg] {
            for encoding in [EncodingKind::PerVehicle, EncodingKind::Central] {
                let (file, scenario) = fresh_file(algo, encoding);
                let env = Environment::new(scenario.clone()).expect("environment");
                let load = || {
                    LearnedPolicy::from_file(
                        &file,
                        Path::new("t"),
                        &scenario,
                        env.network(),
                        Device::Cpu,
                    )
                    .expect("loads")
                };
                let native = load();
                let mut torch = load();
                torch.use_libtorch();
                assert!(
                    native.backend().starts_with("native"),
                    "{}",
                    native.backend()
                );
                assert_eq!(torch.backend(), "libtorch");
                let n = 37;
                let mut rng = Rng::new(3, 0);
                let x: Vec<f32> = (0..n * native.obs_dim)
                    .map(|_| rng.uniform(-2.0, 2.0) as f32)
                    .collect();
                let (a, b) = (
                    native.forward(&x, n).unwrap(),
                    torch.forward(&x, n).unwrap(),
                );
                assert_eq!(a.len(), b.len());
                let worst = a
                    .iter()
                    .zip(&b)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0f32, f32::max);
                assert!(
                    worst <= 1e-5,
                    "{algo:?} {encoding:?}: max |native − libtorch| = {worst}"
                );
            }
        }
    }

    /// The shipped `paper` policy routes and schedules exactly as it does through libtorch
    /// (checked on `tiny` here; docs/BENCHMARKS.md has the release binary's 20 `paper` seeds).
    #[test]
    fn the_shipped_paper_policy_plays_the_same_episodes_natively_and_through_libtorch() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("policies/sac-agdrp-per-vehicle-paper.safetensors");
        let scenario = crate::cli::load_scenario("tiny").expect("built-in scenario");
        let mut env = Environment::new(scenario.clone()).expect("environment");
        let mut native =
            LearnedPolicy::load(&path, &scenario, env.network(), Device::Cpu).expect("loads");
        let mut torch =
            LearnedPolicy::load(&path, &scenario, env.network(), Device::Cpu).expect("loads");
        torch.use_libtorch();
        let a = run_episode(&mut env, &mut native, 1001)
            .expect("runs")
            .metrics;
        let b = run_episode(&mut env, &mut torch, 1001)
            .expect("runs")
            .metrics;
        assert_eq!(a, b);
    }
}
