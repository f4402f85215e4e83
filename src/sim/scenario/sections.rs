//! The sections of a scenario file and their Table I defaults (paper §IV, Table I).
//!
//! Each section is one `[table]` of the TOML; every field has the paper's value as its
//! default, so a file may list only what it changes. `docs/SCENARIOS.md` is the reference.

use crate::model::network::GridSpec;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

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
    /// The probe estimator (`crate::model::probe`) over the BPR one: an observation's weight
    /// halves every this many seconds. None (default): BPR alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probe_half_life_s: Option<f64>,
    /// n₀: the BPR prior counts as this many probe observations. Not written at its default,
    /// so a scenario without the probe estimator hashes as before the key existed (the
    /// shipped policies' `scenario_sha256`).
    #[serde(skip_serializing_if = "is_default_prior")]
    pub probe_prior_reports: f64,
}

fn is_default_prior(n0: &f64) -> bool {
    *n0 == TrafficSection::default().probe_prior_reports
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
    /// The AoI bound of `aoi-guaranteed`, in slots (None: `2·⌈V/N⌉ − 1` from the fleet now).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub aoi_guarantee_slots: Option<u64>,
    /// What `agdrp serve --policy auto` answers next hops with on this scenario: a router
    /// name or a policy file (None: the shipped policy). The measured best of its scenario
    /// (docs/RESULTS.md), so a server started on it serves what its results recommend.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serve: Option<String>,
    /// Seconds the analytic routers add for each turn of a route (a U-turn counts two; 0, the
    /// default: none, as in the paper). Not written at 0, so scenarios hash as before it.
    #[serde(skip_serializing_if = "super::is_default")]
    pub turn_penalty_s: f64,
}

impl PolicySection {
    /// What the analytic routers take from this section: every caller that builds a router
    /// for the scenario (CLI, server, benches, tests) gets it from here.
    pub fn router_params(&self) -> crate::policy::RouterParams {
        crate::policy::RouterParams {
            aoi_penalty: self.aoi_penalty,
            aoi_guarantee_slots: self.aoi_guarantee_slots,
            turn_penalty_s: self.turn_penalty_s,
        }
    }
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
            probe_half_life_s: None,
            probe_prior_reports: 1.0,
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
        PolicySection {
            aoi_penalty: 0.5,
            aoi_guarantee_slots: None,
            serve: None,
            turn_penalty_s: 0.0,
        }
    }
}
