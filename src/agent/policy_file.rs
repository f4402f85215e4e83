//! Self-describing policy files: a trained actor plus everything needed to use it correctly.
//!
//! A policy file is a safetensors file whose tensors are the actor's weights (`actor.*`) and
//! whose metadata key `agdrp` holds a JSON [`PolicyMeta`]: algorithm, encoding, sizes, the
//! training scenario's name and SHA-256, objective, episodes, format version. Loading checks the
//! format and version, the tensors against the declared sizes, and — for the central encoding,
//! which is tied to one V, N and network — that the target scenario fits. The format is
//! documented in `docs/POLICY_FORMAT.md`.

use super::checkpoint::{parse_arrays, read_arrays, write_arrays, CheckpointError};
use super::config::Algo;
use super::spec::{EncodingKind, Objective};
use super::NamedArray;
use crate::model::Network;
use crate::policy::decode::RbDecoding;
use crate::policy::decode::RouteDecoding;
use crate::policy::decode::RouteGuard;
use crate::sim::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The value of the `format` field.
pub const POLICY_FORMAT: &str = "agdrp-policy";
/// The current format version; files of other versions are refused.
pub const POLICY_VERSION: u32 = 1;

/// How the actor's output is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorKind {
    /// DDPG: `tanh(MLP(s))`.
    Deterministic,
    /// SAC: `tanh(mean)` of the squashed Gaussian (the deterministic action).
    SquashedGaussian,
}

/// What a policy file says about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMeta {
    pub format: String,
    pub version: u32,
    pub agdrp_version: String,
    pub algo: Algo,
    pub actor: ActorKind,
    pub encoding: EncodingKind,
    pub objective: Objective,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
    pub scenario: String,
    pub scenario_sha256: String,
    pub vehicles: usize,
    pub rbs: usize,
    pub intersections: usize,
    pub links: usize,
    pub episodes: u64,
    /// How the RB output ranks CVs (per-vehicle; files without it: the paper's `priority`).
    #[serde(default)]
    pub rb_decoding: RbDecoding,
    /// How the direction outputs pick a next hop (per-vehicle; files without it: the paper's
    /// `argmax`).
    #[serde(default)]
    pub route_decoding: RouteDecoding,
    /// Which directions a residual decoding may pick (files without it: `none`, every legal
    /// one; not written when `none`, so such files read as before).
    #[serde(default, skip_serializing_if = "RouteGuard::is_none")]
    pub route_guard: RouteGuard,
}

/// Why a policy file cannot be used.
#[derive(Debug, Error)]
pub enum PolicyFileError {
    #[error(transparent)]
    File(#[from] CheckpointError),
    #[error("{path} is not an agdrp policy file: {reason}")]
    NotAPolicy { path: PathBuf, reason: String },
    #[error(
        "{path}: policy format version {got} is not supported (this agdrp reads version {want})"
    )]
    Version { path: PathBuf, got: u32, want: u32 },
    #[error("{path}: {reason}")]
    Inconsistent { path: PathBuf, reason: String },
    #[error("{path}: a central policy only fits the scenario shape it was trained on ({trained}); this scenario has {got}")]
    DoesNotFit {
        path: PathBuf,
        trained: String,
        got: String,
    },
}

/// A loaded policy file.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyFile {
    pub meta: PolicyMeta,
    /// `actor.*` arrays, sorted by name.
    pub arrays: Vec<NamedArray>,
}

fn shape_of(vehicles: usize, rbs: usize, net: &Network) -> String {
    format!(
        "V = {vehicles}, N = {rbs}, {} intersections, {} links",
        net.num_intersections(),
        net.num_links()
    )
}

impl PolicyFile {
    /// Writes the policy atomically.
    pub fn save(&self, path: &Path) -> Result<(), PolicyFileError> {
        let json = serde_json::to_string(&self.meta).expect("meta serialises");
        let meta = BTreeMap::from([("agdrp".to_string(), json)]);
        Ok(write_arrays(path, &self.arrays, &meta)?)
    }

    /// Reads and validates a policy file.
    pub fn load(path: &Path) -> Result<Self, PolicyFileError> {
        Self::from_parts(path, read_arrays(path)?)
    }

    /// Validates a policy file already read into `bytes` (`path` names it in errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, PolicyFileError> {
        Self::from_parts(path, parse_arrays(path, bytes)?)
    }

    fn from_parts(
        path: &Path,
        (arrays, meta): (Vec<NamedArray>, std::collections::HashMap<String, String>),
    ) -> Result<Self, PolicyFileError> {
        let not = |reason: &str| PolicyFileError::NotAPolicy {
            path: path.into(),
            reason: reason.into(),
        };
        let json = meta
            .get("agdrp")
            .ok_or_else(|| not("no `agdrp` metadata"))?;
        let value: serde_json::Value =
            serde_json::from_str(json).map_err(|e| not(&format!("metadata is not JSON: {e}")))?;
        if value.get("format").and_then(|f| f.as_str()) != Some(POLICY_FORMAT) {
            return Err(not("metadata `format` is not \"agdrp-policy\""));
        }
        let version = value.get("version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
        if version != POLICY_VERSION {
            return Err(PolicyFileError::Version {
                path: path.into(),
                got: version,
                want: POLICY_VERSION,
            });
        }
        let meta: PolicyMeta =
            serde_json::from_value(value).map_err(|e| not(&format!("bad metadata: {e}")))?;
        let file = PolicyFile { meta, arrays };
        file.check_shapes()
            .map_err(|reason| PolicyFileError::Inconsistent {
                path: path.into(),
                reason,
            })?;
        Ok(file)
    }

    /// The MLP layer shapes the metadata implies must be present.
    fn check_shapes(&self) -> Result<(), String> {
        let m = &self.meta;
        if m.hidden.is_empty() || m.obs_dim == 0 || m.act_dim == 0 {
            return Err("metadata declares an empty network".into());
        }
        if self.arrays.is_empty() {
            return Err("no actor tensors".into());
        }
        if let Some(a) = self.arrays.iter().find(|a| !a.name.starts_with("actor.")) {
            return Err(format!("unexpected tensor {:?}", a.name));
        }
        if let Some(a) = self
            .arrays
            .iter()
            .find(|a| a.data.iter().any(|x| !x.is_finite()))
        {
            return Err(format!("tensor {:?} holds non-finite values", a.name));
        }
        // The tensors must be exactly the layers the metadata declares, before anything is
        // built from the metadata: a loader allocates the declared network, so sizes that
        // the file's own tensors do not back (`hidden: [100000, 100000]` over a few bytes)
        // would otherwise allocate without bound.
        let mut want = declared_tensors(m);
        want.sort_by(|a, b| a.0.cmp(&b.0));
        if want.len() != self.arrays.len() {
            return Err(format!(
                "has {} actor tensors, a {:?} actor with hidden {:?} has {}",
                self.arrays.len(),
                m.actor,
                m.hidden,
                want.len()
            ));
        }
        for ((name, shape), a) in want.iter().zip(&self.arrays) {
            if a.name.strip_prefix("actor.") != Some(name.as_str()) {
                return Err(format!(
                    "unexpected tensor {:?} (the metadata declares \"actor.{name}\")",
                    a.name
                ));
            }
            if a.shape != *shape {
                return Err(format!(
                    "tensor {:?} has shape {:?}, the metadata declares {shape:?}",
                    a.name, a.shape
                ));
            }
        }
        Ok(())
    }

    /// Whether the policy can act in `scenario` on `net`: `Err` if not (central policies are tied
    /// to one shape), `Ok(Some(note))` if it can but was trained elsewhere, `Ok(None)` if at home.
    pub fn fits(
        &self,
        path: &Path,
        scenario: &Scenario,
        scenario_sha256: &str,
        net: &Network,
    ) -> Result<Option<String>, PolicyFileError> {
        let m = &self.meta;
        if m.encoding == EncodingKind::Central {
            let want = shape_of(m.vehicles, m.rbs, net);
            let trained = format!(
                "V = {}, N = {}, {} intersections, {} links",
                m.vehicles, m.rbs, m.intersections, m.links
            );
            let mut got = shape_of(scenario.fleet.vehicles, scenario.radio.rbs, net);
            if scenario.demand.is_on() {
                got.push_str(", continuous demand (a fleet that varies)");
            }
            if trained != want || got != trained {
                return Err(PolicyFileError::DoesNotFit {
                    path: path.into(),
                    trained,
                    got,
                });
            }
        }
        if m.scenario_sha256 != scenario_sha256 {
            return Ok(Some(format!(
                "policy was trained on scenario {:?} (sha256 {}…); evaluating on {:?}",
                m.scenario,
                m.scenario_sha256.chars().take(12).collect::<String>(),
                scenario.name
            )));
        }
        Ok(None)
    }
}

/// The actor tensors a policy's metadata declares, by name without `actor.` with their
/// `[out, in]` / `[out]` shapes: the layers `LearnedPolicy` builds (`crate::agent::torch::nets`)
/// and `check_shapes` requires the file to hold exactly.
fn declared_tensors(m: &PolicyMeta) -> Vec<(String, Vec<usize>)> {
    let mut out = Vec::new();
    match m.encoding {
        // Two heads, `[own, one link]` → 1 each, whatever the training network's width.
        EncodingKind::PerLink => {
            let head_in = crate::policy::encoding::PER_LINK_HEAD_IN;
            head_tensors(m, "link.", head_in, 1, &mut out);
            head_tensors(m, "rb.", head_in, 1, &mut out);
        }
        _ => head_tensors(m, "", m.obs_dim, m.act_dim, &mut out),
    }
    out
}

/// The tensors of one MLP of `m.actor`'s kind, `inputs → hidden… → outputs`, named `prefix…`.
fn head_tensors(
    m: &PolicyMeta,
    prefix: &str,
    inputs: usize,
    outputs: usize,
    out: &mut Vec<(String, Vec<usize>)>,
) {
    let mut layer = |name: String, i: usize, o: usize| {
        out.push((format!("{prefix}{name}.weight"), vec![o, i]));
        out.push((format!("{prefix}{name}.bias"), vec![o]));
    };
    let mut dims = vec![inputs];
    dims.extend_from_slice(&m.hidden);
    match m.actor {
        ActorKind::Deterministic => {
            dims.push(outputs);
            for (i, w) in dims.windows(2).enumerate() {
                layer(format!("l{i}"), w[0], w[1]);
            }
        }
        ActorKind::SquashedGaussian => {
            for (i, w) in dims.windows(2).enumerate() {
                layer(format!("trunk.l{i}"), w[0], w[1]);
            }
            let h = dims.last().copied().unwrap_or(inputs);
            layer("mean".into(), h, outputs);
            layer("log_std".into(), h, outputs);
        }
    }
}

/// SHA-256 (hex) of a scenario's canonical JSON form: identifies a training scenario whatever
/// its file's comments or key order.
pub fn scenario_sha256(s: &Scenario) -> String {
    use sha2::Digest;
    let json = serde_json::to_string(s).expect("scenario serialises");
    let d = sha2::Sha256::digest(json.as_bytes());
    d.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A per-vehicle DDPG policy of the declared `hidden` sizes backed by tensors of `real`.
    fn policy(hidden: Vec<usize>, real: &[usize]) -> PolicyFile {
        let mut dims = vec![30];
        dims.extend_from_slice(real);
        dims.push(5);
        let mut arrays = Vec::new();
        for (i, w) in dims.windows(2).enumerate() {
            arrays.push(NamedArray {
                name: format!("actor.l{i}.weight"),
                shape: vec![w[1], w[0]],
                data: vec![0.25; w[0] * w[1]],
            });
            arrays.push(NamedArray {
                name: format!("actor.l{i}.bias"),
                shape: vec![w[1]],
                data: vec![-0.5; w[1]],
            });
        }
        arrays.sort_by(|a, b| a.name.cmp(&b.name));
        PolicyFile {
            meta: PolicyMeta {
                format: POLICY_FORMAT.into(),
                version: POLICY_VERSION,
                agdrp_version: "0.1.0".into(),
                algo: Algo::Ddpg,
                actor: ActorKind::Deterministic,
                encoding: EncodingKind::PerVehicle,
                objective: Objective::Agdrp,
                obs_dim: 30,
                act_dim: 5,
                hidden,
                scenario: "t".into(),
                scenario_sha256: "0".repeat(64),
                vehicles: 4,
                rbs: 2,
                intersections: 6,
                links: 14,
                episodes: 1,
                rb_decoding: RbDecoding::default(),
                route_decoding: RouteDecoding::default(),
                route_guard: RouteGuard::default(),
            },
            arrays,
        }
    }

    /// The bytes `save` writes for `file`.
    fn bytes(file: &PolicyFile) -> Vec<u8> {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("p.safetensors");
        file.save(&p).expect("save");
        std::fs::read(&p).expect("read back")
    }

    const PATH: &str = "p.safetensors";

    #[test]
    fn a_policy_file_round_trips_through_its_bytes() {
        let f = policy(vec![3, 2], &[3, 2]);
        let back = PolicyFile::from_bytes(Path::new(PATH), &bytes(&f)).expect("valid");
        assert_eq!(back, f);
    }

    #[test]
    fn declared_sizes_the_tensors_do_not_back_are_refused_before_anything_is_built() {
        // Before the check, a loader allocated the declared 30×10⁵ + 10⁵×10⁵ + … weights.
        let f = policy(vec![100_000, 100_000], &[2, 2]);
        let e = PolicyFile::from_bytes(Path::new(PATH), &bytes(&f)).unwrap_err();
        assert!(
            matches!(&e, PolicyFileError::Inconsistent { .. }) && e.to_string().contains(PATH),
            "{e}"
        );
        let f = policy(vec![2], &[2, 2]);
        let e = PolicyFile::from_bytes(Path::new(PATH), &bytes(&f)).unwrap_err();
        assert!(e.to_string().contains("actor tensors"), "{e}");
    }

    #[test]
    fn a_training_scenario_hash_of_any_text_is_shown_without_a_panic() {
        // `fits` cut the hash at byte 12, inside the fourth snowman here.
        let mut f = policy(vec![2], &[2]);
        f.meta.scenario_sha256 = "a☃☃☃☃☃".into();
        let f = PolicyFile::from_bytes(Path::new(PATH), &bytes(&f)).expect("valid");
        let s = Scenario::from_toml("name = \"t\"", Path::new(".")).expect("scenario");
        let net = s.build_network().expect("network");
        let note = f.fits(Path::new(PATH), &s, "other", &net).expect("fits");
        assert!(note.is_some_and(|n| n.contains("a☃☃☃")));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_bytes_are_refused_as_a_policy_naming_the_file(
            data in proptest::collection::vec(any::<u8>(), 0..2048),
        ) {
            let e = PolicyFile::from_bytes(Path::new(PATH), &data).unwrap_err();
            prop_assert!(e.to_string().contains(PATH), "{e}");
        }

        #[test]
        fn a_valid_file_with_any_byte_changed_is_refused_or_still_consistent(
            at in any::<prop::sample::Index>(), to in any::<u8>(),
        ) {
            let mut data = bytes(&policy(vec![2], &[2]));
            let i = at.index(data.len());
            data[i] = to;
            if let Ok(f) = PolicyFile::from_bytes(Path::new(PATH), &data) {
                prop_assert!(f.check_shapes().is_ok());
            }
        }

        #[test]
        fn declared_sizes_are_accepted_only_when_the_tensors_have_them(
            hidden in proptest::collection::vec(1usize..1_000_000_000, 1..4),
            real in proptest::collection::vec(1usize..4, 1..4),
        ) {
            let f = policy(hidden.clone(), &real);
            let r = PolicyFile::from_bytes(Path::new(PATH), &bytes(&f));
            prop_assert_eq!(r.is_ok(), hidden == real, "{:?}", r.err().map(|e| e.to_string()));
        }
    }

    /// A scenario key added later must not move the hash of a scenario that does not use it,
    /// or every shipped policy reads as trained elsewhere (evaluate's `note`).
    #[test]
    fn the_shipped_policies_hash_their_training_scenario_as_it_reads_today() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for (policy, scenario) in [
            ("sac-agdrp-per-vehicle-paper", "paper"),
            ("sac-agdrp-per-vehicle-congested", "congested"),
            ("sac-agdrp-per-link-paper", "paper"),
        ] {
            let file = root.join(format!("policies/{policy}.safetensors"));
            let f = PolicyFile::load(&file).expect("a shipped policy loads");
            let s = Scenario::load(&root.join(format!("scenarios/{scenario}.toml")))
                .expect("a built-in scenario loads");
            assert_eq!(f.meta.scenario, s.name, "{policy}");
            assert_eq!(f.meta.scenario_sha256, scenario_sha256(&s), "{policy}");
        }
    }
}
