//! Scenario validation: every value against its allowed range, the error naming the key.
//!
//! The ranges keep the world model of the paper (§II: BPR, AoI, RB slots) well defined — a
//! positive slot, capacity and free-flow speed, at least one RB, and so on.

use super::Scenario;
use std::path::PathBuf;
use thiserror::Error;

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
    #[error("SUMO network {path}: {error}")]
    SumoNetwork {
        path: PathBuf,
        #[source]
        error: crate::model::sumo_net::SumoNetError,
    },
    #[error("invalid network: {0}")]
    Network(crate::model::NetworkError),
    #[error("invalid scenario: fleet.vehicles = {vehicles} needs at least 2 intersections for distinct origin and destination")]
    TooFewIntersections { vehicles: usize },
    #[error("invalid scenario: incident {index} (the {}th [[incident]]): `{field}` = {value} is out of range (allowed: {allowed})", index + 1)]
    Incident {
        index: usize,
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },
    #[error("scenario {scenario:?}: a learned policy cannot act on its network: {clash}")]
    NoCompass {
        scenario: String,
        clash: Box<crate::model::NetworkError>,
    },
    #[error("the central encoding needs a fixed fleet; scenario {scenario:?} has continuous demand ([demand] per_hour > 0 or trips): use the per-vehicle encoding")]
    CentralWithDemand { scenario: String },
    #[error("invalid scenario: incident {index} (the {}th [[incident]]) names road {road:?}, which the network does not have", index + 1)]
    UnknownIncidentRoad { index: usize, road: String },
    #[error("cannot read trip file {path}: {error}")]
    TripsRead {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("trip file {path}: {error}")]
    Trips {
        path: PathBuf,
        #[source]
        error: crate::sim::trips::TripsError,
    },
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

fn factor(x: f64) -> bool {
    x.is_finite() && x > 0.0 && x <= 1.0
}

fn pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}
fn nonneg(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

impl Scenario {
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
        // No standing fleet is allowed when vehicles enter through the run (a trip file alone).
        check(
            (1..=10_000_000).contains(&f.vehicles) || (f.vehicles == 0 && self.demand.is_on()),
            "fleet.vehicles",
            f.vehicles,
            "1..=10000000, or 0 with [demand]",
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
        if let Some(h) = t.probe_half_life_s {
            check(pos(h), "traffic.probe_half_life_s", h, "> 0")?;
        }
        check(
            pos(t.probe_prior_reports),
            "traffic.probe_prior_reports",
            t.probe_prior_reports,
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
        let i = &self.incidents;
        check(
            nonneg(i.per_road_hour) && i.per_road_hour <= 3600.0,
            "incidents.per_road_hour",
            i.per_road_hour,
            "0..=3600",
        )?;
        check(
            pos(i.mean_duration_s),
            "incidents.mean_duration_s",
            i.mean_duration_s,
            "> 0",
        )?;
        check(
            factor(i.capacity_factor),
            "incidents.capacity_factor",
            i.capacity_factor,
            "0 < capacity_factor <= 1",
        )?;
        for (index, inc) in self.incident.iter().enumerate() {
            let bad = |field, value, allowed| ScenarioError::Incident {
                index,
                field,
                value,
                allowed,
            };
            if !nonneg(inc.at_s) {
                return Err(bad("at_s", inc.at_s, ">= 0"));
            }
            if !pos(inc.for_s) {
                return Err(bad("for_s", inc.for_s, "> 0"));
            }
            if !factor(inc.capacity_factor) {
                let allowed = "0 < capacity_factor <= 1";
                return Err(bad("capacity_factor", inc.capacity_factor, allowed));
            }
        }
        if let Err((key, value, allowed)) = self.demand.check() {
            return Err(ScenarioError::Invalid {
                key,
                value: value.to_string(),
                allowed,
            });
        }
        check(
            nonneg(self.policy.aoi_penalty),
            "policy.aoi_penalty",
            self.policy.aoi_penalty,
            ">= 0",
        )?;
        check(
            nonneg(self.policy.turn_penalty_s),
            "policy.turn_penalty_s",
            self.policy.turn_penalty_s,
            ">= 0",
        )?;
        Ok(())
    }
}
