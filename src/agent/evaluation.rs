//! What `agdrp evaluate` reports: a policy's figures over seeds, as a typed summary.
//!
//! `agdrp evaluate --json` prints it, `agdrp experiment` builds its table rows and
//! `summary.json` from it, and [`super::select`] scores checkpoints with it — each reading
//! fields, so a renamed figure is a compile error instead of a NaN read back by key.

use crate::policy::audit::AuditCounts;
use crate::sim::runner::mean_ci95;
use crate::sim::{RunSummary, Scenario};
use serde::{Deserialize, Serialize};

/// Figures that may be NaN (a travel time with no arrival, a CI95 over one seed, a share of
/// no deviation) are written as JSON `null` (as is any other non-finite value) and read back
/// as NaN.
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// `agdrp evaluate --json`: a policy's means over seeds (with the 95% CI half-widths the
/// report quotes) and every seed's own run, so that callers read figures by field. The JSON
/// is [`Evaluation::to_json`], its keys sorted as they have always been printed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Evaluation {
    pub scenario: String,
    pub policy: String,
    pub seeds: Vec<u64>,
    pub note: Option<String>,
    pub vehicles: usize,
    pub arrived: f64,
    pub arrival_rate: f64,
    pub steps: f64,
    pub slot_ms: f64,
    pub mean_aoi_slots: f64,
    pub mean_aoi_slots_ci95: f64,
    /// The largest AoI any CV had on any seed.
    pub max_aoi_slots: u64,
    pub mean_aoi_ms: f64,
    pub aoi_bound_slots: f64,
    pub mean_road_travel_time_s: f64,
    pub mean_road_travel_time_s_ci95: f64,
    pub mean_vehicle_travel_time_s: f64,
    pub mean_vehicle_travel_time_s_ci95: f64,
    pub total_reward: f64,
    pub mean_reward: f64,
    pub mean_reward_ci95: f64,
    pub wall_s: f64,
    pub steps_per_s: f64,
    pub per_seed: Vec<RunSummary>,
    /// With `--route-audit`: where the next hops departed from the reference router.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route_audit: Option<RouteAuditSummary>,
}

impl Evaluation {
    /// Averages `runs` (one per seed of `seeds`, in order) of `policy` in `scenario`.
    pub fn from_runs(
        scenario: &Scenario,
        policy: String,
        seeds: &[u64],
        note: Option<String>,
        runs: Vec<RunSummary>,
    ) -> Self {
        let col = |f: fn(&RunSummary) -> f64| per_seed_ci95(&runs, f);
        let aoi = col(|r| r.metrics.mean_aoi_slots);
        let road = col(|r| r.metrics.mean_road_travel_time_s);
        let veh = col(|r| r.metrics.mean_vehicle_travel_time_s);
        let rew = col(|r| r.metrics.mean_reward);
        let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
        let steps: f64 = runs.iter().map(|r| r.metrics.steps as f64).sum();
        Evaluation {
            scenario: scenario.name.clone(),
            policy,
            seeds: seeds.to_vec(),
            note,
            vehicles: scenario.fleet.vehicles,
            arrived: col(|r| r.metrics.arrived as f64).0,
            arrival_rate: col(|r| r.metrics.arrival_rate).0,
            steps: steps / runs.len() as f64,
            slot_ms: scenario.slot_ms,
            mean_aoi_slots: aoi.0,
            mean_aoi_slots_ci95: aoi.1,
            max_aoi_slots: runs
                .iter()
                .map(|r| r.metrics.max_aoi_slots)
                .max()
                .unwrap_or(0),
            mean_aoi_ms: aoi.0 * scenario.slot_ms,
            aoi_bound_slots: scenario.aoi_bound_slots(),
            mean_road_travel_time_s: road.0,
            mean_road_travel_time_s_ci95: road.1,
            mean_vehicle_travel_time_s: veh.0,
            mean_vehicle_travel_time_s_ci95: veh.1,
            total_reward: col(|r| r.metrics.total_reward).0,
            mean_reward: rew.0,
            mean_reward_ci95: rew.1,
            wall_s: wall,
            steps_per_s: if wall > 0.0 {
                steps / wall
            } else {
                f64::INFINITY
            },
            per_seed: runs,
            route_audit: None,
        }
    }

    /// Mean and 95% CI half-width over the seeds of a figure the summary keeps no CI of
    /// (the arrival rate, the episode return).
    pub fn ci95_of(&self, f: fn(&RunSummary) -> f64) -> (f64, f64) {
        per_seed_ci95(&self.per_seed, f)
    }

    /// The `--json` object. It goes through a `serde_json::Value`, whose object keys are
    /// sorted: the order `agdrp evaluate` has always printed.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("an evaluation serialises")
    }
}

fn per_seed_ci95(runs: &[RunSummary], f: fn(&RunSummary) -> f64) -> (f64, f64) {
    mean_ci95(&runs.iter().map(f).collect::<Vec<_>>())
}

/// A route audit's counts with their ratios (NaN where the denominator is 0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuditFigures {
    pub decisions: u64,
    pub deviations: u64,
    pub truly_cheaper: u64,
    pub truly_dearer: u64,
    pub sum_true_log_ratio: f64,
    #[serde(with = "nan_as_null")]
    pub deviation_rate: f64,
    #[serde(with = "nan_as_null")]
    pub truly_cheaper_share: f64,
    #[serde(with = "nan_as_null")]
    pub truly_dearer_share: f64,
    #[serde(with = "nan_as_null")]
    pub mean_true_log_ratio: f64,
}

impl AuditFigures {
    /// `c` with the ratios [`AuditCounts::report`] derives, read from that report through
    /// serde: a key it renames or drops is an error naming it, not a NaN.
    pub fn of(c: &AuditCounts) -> Result<Self, serde_json::Error> {
        serde_json::from_value(c.report())
    }
}

/// One seed's route audit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedAudit {
    pub seed: u64,
    #[serde(flatten)]
    pub figures: AuditFigures,
}

/// `route_audit` of `agdrp evaluate --route-audit`: the counts over all seeds, the reference
/// router, and each seed's counts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RouteAuditSummary {
    pub reference: String,
    #[serde(flatten)]
    pub figures: AuditFigures,
    pub per_seed: Vec<SeedAudit>,
}
