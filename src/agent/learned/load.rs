//! Building a [`LearnedPolicy`]: from a policy file (its actor rebuilt for libtorch and, on
//! CPU, in plain Rust) or from a TorchScript module checked against the per-vehicle contract.

use super::native::NativeNet;
use super::{encoder_for, LearnedPolicy, LoadError, Net};
use crate::agent::config::ActorShape;
use crate::agent::policy_file::{scenario_sha256, ActorKind, PolicyFile};
use crate::agent::spec::EncodingKind;
use crate::agent::torch::nets::{DeterministicActor, GaussianActor};
use crate::model::rng::Rng;
use crate::model::Network;
use crate::policy::decode::{PerVehicleDecoding, RbDecoding, RouteDecoding};
use crate::policy::encoding::{
    per_link_act_dim, per_link_obs_dim, Encoder, PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM,
    PER_VEHICLE_OWN, PER_VEHICLE_PER_DIR,
};
use crate::policy::slots::SlotLayout;
use crate::sim::Scenario;
use agdrp_mlp::NativeActor;
use std::path::Path;
use tch::{nn, CModule, Device, Kind, Tensor};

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
        Self::from_checked_file(&file, path, scenario, net, device)
    }

    /// [`LearnedPolicy::load`] from the file's bytes, already read (`path` names it in errors
    /// and its extension tells a TorchScript `.pt` from a policy file): what the server's
    /// policy swap loads, so that the bytes it checked are the bytes it runs.
    pub fn load_bytes(
        path: &Path,
        bytes: &[u8],
        scenario: &Scenario,
        net: &Network,
        device: Device,
    ) -> Result<Self, LoadError> {
        if path.extension().is_some_and(|e| e == "pt") {
            let m = CModule::load_data_on_device(&mut std::io::Cursor::new(bytes), device);
            return Self::from_script(m, path, scenario, net, device);
        }
        let file = PolicyFile::from_bytes(path, bytes)?;
        Self::from_checked_file(&file, path, scenario, net, device)
    }

    /// [`LearnedPolicy::from_file`] once the file is checked against `scenario` (`note` set).
    fn from_checked_file(
        file: &PolicyFile,
        path: &Path,
        scenario: &Scenario,
        net: &Network,
        device: Device,
    ) -> Result<Self, LoadError> {
        let sha = scenario_sha256(scenario);
        let note = file.fits(path, scenario, &sha, net)?;
        let mut p = Self::from_file(file, path, scenario, net, device)?;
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
        if m.encoding != EncodingKind::PerLink {
            fits_compass(path, net)?;
        }
        let layout = match m.encoding {
            EncodingKind::PerLink => SlotLayout::for_network(net),
            _ => SlotLayout::Compass,
        };
        let (od, ad) = match m.encoding {
            EncodingKind::PerVehicle => (PER_VEHICLE_OBS_DIM, PER_VEHICLE_ACT_DIM),
            EncodingKind::PerLink => (
                per_link_obs_dim(layout.width()),
                per_link_act_dim(layout.width()),
            ),
            EncodingKind::Central => (
                Encoder::central_obs_dim(scenario.fleet.vehicles, net),
                Encoder::central_act_dim(scenario.fleet.vehicles, scenario.radio.rbs),
            ),
        };
        let bad = |reason: String| LoadError::Weights {
            path: path.display().to_string(),
            reason,
        };
        // A per-link file declares the sizes it was trained at (its training network's
        // slots); its heads fit any width.
        let declared_fit = match m.encoding {
            EncodingKind::PerLink => {
                m.obs_dim > PER_VEHICLE_OWN
                    && (m.obs_dim - PER_VEHICLE_OWN) % PER_VEHICLE_PER_DIR == 0
                    && m.act_dim == (m.obs_dim - PER_VEHICLE_OWN) / PER_VEHICLE_PER_DIR + 1
            }
            _ => (m.obs_dim, m.act_dim) == (od, ad),
        };
        if !declared_fit {
            return Err(bad(format!(
                "declares obs/act dims {}/{}, the {} encoding needs {od}/{ad}",
                m.obs_dim,
                m.act_dim,
                m.encoding.name()
            )));
        }
        let vs = nn::VarStore::new(device);
        let mut rng = Rng::new(0, 0);
        let shape = match m.encoding {
            EncodingKind::PerLink => ActorShape::PerLink {
                own: PER_VEHICLE_OWN,
                per_link: PER_VEHICLE_PER_DIR,
                width: layout.width(),
            },
            _ => ActorShape::Dense,
        };
        let netw = match m.actor {
            ActorKind::Deterministic => Net::Det(DeterministicActor::with_shape(
                &vs.root(),
                shape,
                od,
                &m.hidden,
                ad,
                None,
                &mut rng,
            )),
            ActorKind::SquashedGaussian => Net::Gauss(GaussianActor::with_shape(
                &vs.root(),
                shape,
                od,
                &m.hidden,
                ad,
                &mut rng,
            )),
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
            act_dim: ad,
            net: netw,
            native,
            _vs: Some(vs),
            device,
            encoder: encoder_for(scenario, net),
            decoding: PerVehicleDecoding::new(m.rb_decoding, m.route_decoding)
                .with_route_guard(m.route_guard)
                .with_layout(layout),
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
        let m = CModule::load_on_device(path, device);
        Self::from_script(m, path, scenario, net, device)
    }

    fn from_script(
        m: Result<CModule, tch::TchError>,
        path: &Path,
        scenario: &Scenario,
        net: &Network,
        device: Device,
    ) -> Result<Self, LoadError> {
        fits_compass(path, net)?;
        let p = path.display().to_string();
        let mut m = m.map_err(|e| LoadError::Script {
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
            act_dim: PER_VEHICLE_ACT_DIM,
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
}

/// The file's actor in plain Rust: its linear layers in forward order (DDPG `l0…lk`; SAC
/// `trunk.l0…` then `mean`, the log σ head being unused by the deterministic action), for a
/// `per-link` file once under `link.` and once under `rb.`.
fn native_actor(file: &PolicyFile) -> Result<NativeNet, String> {
    let m = &file.meta;
    match m.encoding {
        EncodingKind::PerLink => Ok(NativeNet::PerLink {
            link: native_head(file, "link.")?,
            rb: native_head(file, "rb.")?,
            own: PER_VEHICLE_OWN,
            per_link: PER_VEHICLE_PER_DIR,
        }),
        _ => native_head(file, "").map(NativeNet::Dense),
    }
}

/// One MLP of the file (its tensors `actor.PREFIX…`) as a [`NativeActor`].
fn native_head(file: &PolicyFile, prefix: &str) -> Result<NativeActor, String> {
    let m = &file.meta;
    let hidden = m.hidden.len();
    let names: Vec<String> = match m.actor {
        ActorKind::Deterministic => (0..=hidden).map(|i| format!("{prefix}l{i}")).collect(),
        ActorKind::SquashedGaussian => (0..hidden)
            .map(|i| format!("{prefix}trunk.l{i}"))
            .chain([format!("{prefix}mean")])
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

/// The `per-vehicle` and `central` encodings score the four compass directions out of an
/// intersection (docs/POLICY_FORMAT.md): a network with two outgoing links in one direction
/// somewhere is refused naming it (a `per-link` policy acts on any network).
fn fits_compass(path: &Path, net: &Network) -> Result<(), LoadError> {
    net.compass().map(|_| ()).map_err(|e| LoadError::Network {
        path: path.display().to_string(),
        clash: Box::new(e.clone()),
    })
}
