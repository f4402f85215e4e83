//! Scenario files (TOML): every Table I parameter plus the time model, estimator and reward.
//!
//! Every section has Table I defaults, so a file may list only what it changes, but the shipped
//! scenarios spell everything out. Unknown keys are errors (serde names the key and the keys
//! allowed), and [`Scenario::validate`] names any out-of-range value with its allowed range.
//! The full reference is `docs/SCENARIOS.md`.

use crate::model::network_json::{parse_network_json, NetworkDefaults};
use crate::model::{Bpr, BsConfig, Estimator, GridSpec, Network};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A whole scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Default seed of `reset` (fleet origins, destinations, speeds, estimator noise).
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// Duration of one radio slot = one simulator step (ms).
    #[serde(default = "d_slot_ms")]
    pub slot_ms: f64,
    /// Episode cap in steps.
    #[serde(default = "d_max_steps")]
    pub max_steps: u64,
    #[serde(default)]
    pub network: NetworkSection,
    #[serde(default)]
    pub fleet: FleetSection,
    #[serde(default)]
    pub radio: RadioSection,
    #[serde(default)]
    pub traffic: TrafficSection,
    #[serde(default)]
    pub reward: RewardSection,
    #[serde(default)]
    pub policy: PolicySection,
}

/// The road graph: the Annex A grid, or a JSON file (`file`, relative to the scenario).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkSection {
    pub rows: usize,
    pub cols: usize,
    pub block_x_m: f64,
    pub block_y_m: f64,
    /// v_ff: free-flow speed that defines ft = length / v_ff (13.9 m/s → 18 s / 31 s).
    pub free_flow_mps: f64,
    /// C_l for every link (a file may override per road).
    pub capacity: f64,
    /// A JSON network (see `docs/NETWORK_FORMAT.md`); when set the grid keys are ignored.
    pub file: Option<PathBuf>,
}

/// The CVs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetSection {
    /// V.
    pub vehicles: usize,
    pub speed_min_mps: f64,
    pub speed_max_mps: f64,
    /// A_v(0) in slots.
    pub initial_aoi_slots: u64,
}

/// The radio cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadioSection {
    /// N: RBs per slot.
    pub rbs: usize,
}

/// BPR and the BS estimator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficSection {
    pub bpr_alpha: f64,
    pub bpr_beta: f64,
    /// `noisy` (default) or `paper-code` (the published code's estimator).
    pub estimator: EstimatorName,
    /// κ: capacity-noise standard deviation per second of mean link AoI (`noisy`).
    pub kappa: f64,
    /// Lower clip of Ĉ (`noisy`).
    pub capacity_floor: f64,
    /// ΔM (`paper-code`).
    pub paper_delta_m: f64,
    /// AoI_max in slots (`paper-code`).
    pub paper_aoi_max_slots: f64,
}

/// Estimator choice in a scenario file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorName {
    Noisy,
    PaperCode,
}

/// `r_t = −w·mean_l T_l / time_scale_s − w′·mean_l A_l(t) / aoi_scale_slots`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardSection {
    pub w: f64,
    /// w′ (0 = the paper's travel-time-only baseline).
    pub w_aoi: f64,
    /// Normaliser of road travel time; default: the network's mean free-flow time.
    pub time_scale_s: Option<f64>,
    /// Normaliser of road AoI; default: V/N (one round-robin cycle).
    pub aoi_scale_slots: Option<f64>,
}

/// The reward's normalisers, resolved for one network: what the reward divides road travel
/// time and road AoI by, and what the learned encodings divide their features by, so that one
/// encoding and one reward serve every scenario. The one place they are derived:
/// [`Scenario::reward_scales`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardScales {
    /// τ_T: `reward.time_scale_s`, default the network's mean free-flow time (seconds).
    pub time_s: f64,
    /// τ_A: `reward.aoi_scale_slots`, default V/N, one round-robin cycle (slots).
    pub aoi_slots: f64,
}

/// Parameters of the analytic policies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySection {
    /// λ of `aoi-aware`: link cost `T̂·(1 + λ·A_l·slot_s/ft)`.
    pub aoi_penalty: f64,
}

impl PolicySection {
    /// What the analytic routers take from this section: every caller that builds a router
    /// for the scenario (CLI, server, benches, tests) gets it from here.
    pub fn router_params(&self) -> crate::policy::RouterParams {
        crate::policy::RouterParams {
            aoi_penalty: self.aoi_penalty,
        }
    }
}

fn d_seed() -> u64 {
    1
}
fn d_slot_ms() -> f64 {
    100.0
}
fn d_max_steps() -> u64 {
    20_000
}

impl Default for NetworkSection {
    fn default() -> Self {
        let g = GridSpec::default();
        NetworkSection {
            rows: g.rows,
            cols: g.cols,
            block_x_m: g.block_x_m,
            block_y_m: g.block_y_m,
            free_flow_mps: g.free_flow_mps,
            capacity: g.capacity,
            file: None,
        }
    }
}
impl Default for FleetSection {
    fn default() -> Self {
        FleetSection {
            vehicles: 40,
            speed_min_mps: 5.0,
            speed_max_mps: 10.0,
            initial_aoi_slots: 5,
        }
    }
}
impl Default for RadioSection {
    fn default() -> Self {
        RadioSection { rbs: 10 }
    }
}
impl Default for TrafficSection {
    fn default() -> Self {
        TrafficSection {
            bpr_alpha: 0.15,
            bpr_beta: 4.0,
            estimator: EstimatorName::Noisy,
            kappa: 0.5,
            capacity_floor: 0.5,
            paper_delta_m: 2.0,
            paper_aoi_max_slots: 10.0,
        }
    }
}
impl Default for RewardSection {
    fn default() -> Self {
        RewardSection {
            w: 1.0,
            w_aoi: 1.0,
            time_scale_s: None,
            aoi_scale_slots: None,
        }
    }
}
impl Default for PolicySection {
    fn default() -> Self {
        PolicySection { aoi_penalty: 0.5 }
    }
}

/// Why a scenario could not be used.
#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {error}")]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("malformed scenario: {0}")]
    Toml(toml::de::Error),
    #[error("invalid scenario: `{key}` = {value} is out of range (allowed: {allowed})")]
    Invalid {
        key: &'static str,
        value: String,
        allowed: &'static str,
    },
    #[error("cannot read network file {path}: {error}")]
    NetworkRead {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("network file {path}: {error}")]
    NetworkFile {
        path: PathBuf,
        error: crate::model::network_json::NetworkFileError,
    },
    #[error("invalid network: {0}")]
    Network(crate::model::NetworkError),
    #[error("invalid scenario: fleet.vehicles = {vehicles} needs at least 2 intersections for distinct origin and destination")]
    TooFewIntersections { vehicles: usize },
}

fn check(
    ok: bool,
    key: &'static str,
    value: impl ToString,
    allowed: &'static str,
) -> Result<(), ScenarioError> {
    if ok {
        Ok(())
    } else {
        Err(ScenarioError::Invalid {
            key,
            value: value.to_string(),
            allowed,
        })
    }
}

fn pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}
fn nonneg(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

impl Scenario {
    /// Parses and validates scenario text. Relative network files resolve against `base_dir`.
    pub fn from_toml(text: &str, base_dir: &Path) -> Result<Self, ScenarioError> {
        let mut s: Scenario = toml::from_str(text).map_err(ScenarioError::Toml)?;
        if let Some(f) = &s.network.file {
            if f.is_relative() {
                s.network.file = Some(base_dir.join(f));
            }
        }
        s.validate()?;
        Ok(s)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Scenario::from_toml(&text, path.parent().unwrap_or(Path::new(".")))
    }

    /// Checks every value against its allowed range; the error names the key.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        check(
            pos(self.slot_ms) && self.slot_ms <= 10_000.0,
            "slot_ms",
            self.slot_ms,
            "0 < slot_ms <= 10000",
        )?;
        check(
            (1..=100_000_000).contains(&self.max_steps),
            "max_steps",
            self.max_steps,
            "1..=100000000",
        )?;
        let n = &self.network;
        if n.file.is_none() {
            check(
                (1..=1000).contains(&n.rows),
                "network.rows",
                n.rows,
                "1..=1000",
            )?;
            check(
                (1..=1000).contains(&n.cols),
                "network.cols",
                n.cols,
                "1..=1000",
            )?;
            check(
                n.rows * n.cols >= 2,
                "network.cols",
                n.cols,
                "rows × cols >= 2",
            )?;
            check(pos(n.block_x_m), "network.block_x_m", n.block_x_m, "> 0")?;
            check(pos(n.block_y_m), "network.block_y_m", n.block_y_m, "> 0")?;
        }
        check(
            pos(n.free_flow_mps),
            "network.free_flow_mps",
            n.free_flow_mps,
            "> 0",
        )?;
        check(pos(n.capacity), "network.capacity", n.capacity, "> 0")?;
        let f = &self.fleet;
        check(
            (1..=10_000_000).contains(&f.vehicles),
            "fleet.vehicles",
            f.vehicles,
            "1..=10000000",
        )?;
        check(
            pos(f.speed_min_mps),
            "fleet.speed_min_mps",
            f.speed_min_mps,
            "> 0",
        )?;
        check(
            f.speed_max_mps.is_finite() && f.speed_max_mps >= f.speed_min_mps,
            "fleet.speed_max_mps",
            f.speed_max_mps,
            ">= fleet.speed_min_mps",
        )?;
        check(
            f.initial_aoi_slots <= 1_000_000,
            "fleet.initial_aoi_slots",
            f.initial_aoi_slots,
            "0..=1000000",
        )?;
        check(
            (1..=1_000_000).contains(&self.radio.rbs),
            "radio.rbs",
            self.radio.rbs,
            "1..=1000000",
        )?;
        let t = &self.traffic;
        check(
            nonneg(t.bpr_alpha),
            "traffic.bpr_alpha",
            t.bpr_alpha,
            ">= 0",
        )?;
        check(
            pos(t.bpr_beta) && t.bpr_beta <= 16.0,
            "traffic.bpr_beta",
            t.bpr_beta,
            "0 < beta <= 16",
        )?;
        check(nonneg(t.kappa), "traffic.kappa", t.kappa, ">= 0")?;
        check(
            pos(t.capacity_floor),
            "traffic.capacity_floor",
            t.capacity_floor,
            "> 0",
        )?;
        check(
            nonneg(t.paper_delta_m),
            "traffic.paper_delta_m",
            t.paper_delta_m,
            ">= 0",
        )?;
        check(
            pos(t.paper_aoi_max_slots),
            "traffic.paper_aoi_max_slots",
            t.paper_aoi_max_slots,
            "> 0",
        )?;
        let r = &self.reward;
        check(nonneg(r.w), "reward.w", r.w, ">= 0")?;
        check(nonneg(r.w_aoi), "reward.w_aoi", r.w_aoi, ">= 0")?;
        if let Some(x) = r.time_scale_s {
            check(pos(x), "reward.time_scale_s", x, "> 0")?;
        }
        if let Some(x) = r.aoi_scale_slots {
            check(pos(x), "reward.aoi_scale_slots", x, "> 0")?;
        }
        check(
            nonneg(self.policy.aoi_penalty),
            "policy.aoi_penalty",
            self.policy.aoi_penalty,
            ">= 0",
        )?;
        Ok(())
    }

    /// Builds the road network (grid or file).
    pub fn build_network(&self) -> Result<Network, ScenarioError> {
        let n = &self.network;
        let net = match &n.file {
            Some(path) => {
                let text =
                    std::fs::read_to_string(path).map_err(|error| ScenarioError::NetworkRead {
                        path: path.clone(),
                        error,
                    })?;
                let d = NetworkDefaults {
                    free_flow_mps: n.free_flow_mps,
                    capacity: n.capacity,
                };
                parse_network_json(&text, d).map_err(|error| ScenarioError::NetworkFile {
                    path: path.clone(),
                    error,
                })?
            }
            None => Network::grid(GridSpec {
                rows: n.rows,
                cols: n.cols,
                block_x_m: n.block_x_m,
                block_y_m: n.block_y_m,
                free_flow_mps: n.free_flow_mps,
                capacity: n.capacity,
            })
            .map_err(ScenarioError::Network)?,
        };
        Ok(net)
    }

    /// The reward's normalisers on `net` (this scenario's network): the reward, the
    /// encodings and the progress potential all take them from here.
    pub fn reward_scales(&self, net: &Network) -> RewardScales {
        RewardScales {
            time_s: self
                .reward
                .time_scale_s
                .unwrap_or_else(|| net.mean_free_flow_s()),
            aoi_slots: self
                .reward
                .aoi_scale_slots
                .unwrap_or(self.fleet.vehicles as f64 / self.radio.rbs as f64),
        }
    }

    /// Seconds per slot.
    pub fn slot_s(&self) -> f64 {
        self.slot_ms / 1000.0
    }

    pub fn bpr(&self) -> Bpr {
        Bpr {
            alpha: self.traffic.bpr_alpha,
            beta: self.traffic.bpr_beta,
        }
    }

    pub fn estimator(&self) -> Estimator {
        let t = &self.traffic;
        match t.estimator {
            EstimatorName::Noisy => Estimator::Noisy {
                kappa: t.kappa,
                capacity_floor: t.capacity_floor,
            },
            EstimatorName::PaperCode => Estimator::PaperCode {
                delta_m: t.paper_delta_m,
                aoi_max_slots: t.paper_aoi_max_slots,
            },
        }
    }

    /// The BS estimator configuration for an episode seed.
    pub fn bs_config(&self, seed: u64) -> BsConfig {
        BsConfig {
            estimator: self.estimator(),
            bpr: self.bpr(),
            slot_s: self.slot_s(),
            noise_seed: seed,
        }
    }

    /// `(V/N − 1)/2` for this scenario's full fleet.
    pub fn aoi_bound_slots(&self) -> f64 {
        crate::model::aoi::aoi_bound_slots(self.fleet.vehicles, self.radio.rbs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(text, Path::new("."))
    }

    #[test]
    fn an_empty_file_with_a_name_is_table_one() {
        let s = parse("name = \"t\"").unwrap();
        assert_eq!(
            (s.fleet.vehicles, s.radio.rbs, s.network.capacity),
            (40, 10, 4.0)
        );
        assert_eq!(s.aoi_bound_slots(), 1.5);
        assert_eq!(s.build_network().unwrap().num_roads(), 24);
    }

    #[test]
    fn unknown_keys_are_named() {
        let e = parse("name = \"t\"\n[fleet]\nvehicels = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("vehicels"), "{e}");
        let e = parse("name = \"t\"\nsloot_ms = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sloot_ms"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_the_key_and_the_range() {
        let cases = [
            ("slot_ms = 0", "slot_ms"),
            ("[fleet]\nvehicles = 0", "fleet.vehicles"),
            (
                "[fleet]\nspeed_min_mps = 10\nspeed_max_mps = 5",
                "fleet.speed_max_mps",
            ),
            ("[radio]\nrbs = 0", "radio.rbs"),
            ("[traffic]\nkappa = -1", "traffic.kappa"),
            ("[network]\nrows = 0", "network.rows"),
            ("[reward]\ntime_scale_s = 0", "reward.time_scale_s"),
            ("[traffic]\nestimator = \"psychic\"", "psychic"),
            ("[fleet]\nvehicles = \"forty\"", "vehicles"),
        ];
        for (body, key) in cases {
            let e = parse(&format!("name = \"t\"\n{body}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{body:?}: {e}");
        }
        let e = parse("name = \"t\"\n[radio]\nrbs = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("1..=1000000"), "{e}");
    }

    #[test]
    fn a_missing_network_file_is_named() {
        let s = parse("name = \"t\"\n[network]\nfile = \"nope.json\"\n").unwrap();
        let e = s.build_network().unwrap_err().to_string();
        assert!(e.contains("nope.json"), "{e}");
    }
}
