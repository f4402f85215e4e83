//! Scenario files (TOML): every Table I parameter plus the time model, estimator and reward.
//!
//! Every section has Table I defaults, so a file may list only what it changes, but the shipped
//! scenarios spell everything out. Unknown keys are errors (serde names the key and the keys
//! allowed), and [`Scenario::validate`] names any out-of-range value with its allowed range.
//! The full reference is `docs/SCENARIOS.md`.

mod sections;
mod validate;

pub use sections::{
    EstimatorName, FleetSection, NetworkSection, PolicySection, RadioSection, RewardScales,
    RewardSection, TrafficSection,
};
pub use validate::ScenarioError;

use crate::model::network_json::{build_network, parse_network_json, NetworkDefaults};
use crate::model::sumo_net::read_sumo_net;
use crate::model::{Bpr, BsConfig, Estimator, GridSpec, Network};
use crate::sim::demand::DemandSection;
use crate::sim::incidents::{IncidentsSection, ScriptedIncident};
use crate::sim::trips::{read_sumo_trips, resolve, TripTable};
use serde::{Deserialize, Serialize};
use std::path::Path;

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
    /// Random incidents (issue #27; off by default).
    #[serde(default, skip_serializing_if = "is_default")]
    pub incidents: IncidentsSection,
    /// Scripted incidents, `[[incident]]` tables.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub incident: Vec<ScriptedIncident>,
    /// Vehicles entering through the run (issue #27; off by default: the fleet alone).
    #[serde(default, skip_serializing_if = "is_default")]
    pub demand: DemandSection,
}

fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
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

impl Scenario {
    /// Parses and validates scenario text. Relative network files resolve against `base_dir`.
    pub fn from_toml(text: &str, base_dir: &Path) -> Result<Self, ScenarioError> {
        let mut s: Scenario = toml::from_str(text).map_err(ScenarioError::Toml)?;
        for f in [&mut s.network.file, &mut s.demand.trips]
            .into_iter()
            .flatten()
        {
            if f.is_relative() {
                *f = base_dir.join(&*f);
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

    /// Builds the road network (grid, JSON file, or SUMO `.net.xml[.gz]`).
    pub fn build_network(&self) -> Result<Network, ScenarioError> {
        let n = &self.network;
        let net = match &n.file {
            Some(path) => {
                let d = NetworkDefaults {
                    free_flow_mps: n.free_flow_mps,
                    capacity: n.capacity,
                };
                let unreadable = |error| ScenarioError::NetworkRead {
                    path: path.clone(),
                    error,
                };
                if is_sumo_net(path) {
                    // `network.capacity` is per lane for a SUMO network (docs/SUMO.md).
                    let bytes = std::fs::read(path).map_err(unreadable)?;
                    let import = read_sumo_net(&bytes, n.capacity).map_err(|error| {
                        ScenarioError::SumoNetwork {
                            path: path.clone(),
                            error,
                        }
                    })?;
                    build_network(&import.network, d).map_err(|error| {
                        ScenarioError::NetworkFile {
                            path: path.clone(),
                            error: error.into(),
                        }
                    })?
                } else {
                    let text = std::fs::read_to_string(path).map_err(unreadable)?;
                    parse_network_json(&text, d).map_err(|error| ScenarioError::NetworkFile {
                        path: path.clone(),
                        error,
                    })?
                }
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
        if let Some((index, i)) = self
            .incident
            .iter()
            .enumerate()
            .find(|(_, i)| crate::sim::incidents::road_by_name(&net, &i.road).is_none())
        {
            return Err(ScenarioError::UnknownIncidentRoad {
                index,
                road: i.road.clone(),
            });
        }
        Ok(net)
    }

    /// The trip file of `[demand] trips`, resolved on `net` (this scenario's network); empty
    /// without one.
    pub fn load_trips(&self, net: &Network) -> Result<TripTable, ScenarioError> {
        let Some(path) = &self.demand.trips else {
            return Ok(TripTable::default());
        };
        let bytes = std::fs::read(path).map_err(|error| ScenarioError::TripsRead {
            path: path.clone(),
            error,
        })?;
        let bad = |error| ScenarioError::Trips {
            path: path.clone(),
            error,
        };
        let trips = read_sumo_trips(&bytes).map_err(bad)?;
        resolve(&trips, net, self.slot_s()).map_err(bad)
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
                // At least one CV's worth: a trip file may stand in for the whole fleet.
                .unwrap_or(self.fleet.vehicles.max(1) as f64 / self.radio.rbs as f64),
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
            probe: self.traffic.probe_half_life_s.map(|half_life_s| {
                crate::model::probe::ProbeConfig {
                    half_life_s,
                    prior_reports: self.traffic.probe_prior_reports,
                }
            }),
        }
    }

    /// `(V/N − 1)/2` for this scenario's full fleet.
    pub fn aoi_bound_slots(&self) -> f64 {
        crate::model::aoi::aoi_bound_slots(self.fleet.vehicles, self.radio.rbs)
    }
}

/// Whether `path` names a SUMO network (`.net.xml`, `.net.xml.gz`) rather than a JSON one.
pub fn is_sumo_net(path: &Path) -> bool {
    let name = path.to_string_lossy();
    name.ends_with(".net.xml") || name.ends_with(".net.xml.gz")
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

    use proptest::prelude::*;

    /// Keys with a range of their own, and what a value of theirs looks like in TOML.
    const RANGED: [(&str, &str); 16] = [
        ("", "slot_ms"),
        ("", "max_steps"),
        ("network", "rows"),
        ("network", "cols"),
        ("network", "block_x_m"),
        ("network", "free_flow_mps"),
        ("network", "capacity"),
        ("fleet", "vehicles"),
        ("fleet", "initial_aoi_slots"),
        ("radio", "rbs"),
        ("traffic", "bpr_alpha"),
        ("traffic", "bpr_beta"),
        ("traffic", "kappa"),
        ("reward", "w"),
        ("policy", "aoi_penalty"),
        ("policy", "turn_penalty_s"),
    ];

    fn toml_value() -> impl Strategy<Value = String> {
        prop_oneof![
            any::<i64>().prop_map(|n| n.to_string()),
            (-3i64..2000).prop_map(|n| n.to_string()),
            any::<f64>().prop_map(|x| format!("{x:?}")),
            (-1.0f64..100.0).prop_map(|x| format!("{x:?}")),
            Just("nan".to_owned()),
            Just("inf".to_owned()),
            Just("-inf".to_owned()),
            Just("\"ten\"".to_owned()),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_text_is_a_scenario_or_an_error_never_a_panic(
            text in prop_oneof![any::<String>(), "(\\[[a-z]{1,8}\\]\n)?[a-z_]{1,12} = [-0-9.e]{1,8}\n"],
        ) {
            if let Err(e) = parse(&text) {
                prop_assert!(!e.to_string().is_empty());
            }
        }

        #[test]
        fn a_value_for_a_ranged_key_is_accepted_in_range_or_refused_naming_the_key(
            key in proptest::sample::select(RANGED.to_vec()), value in toml_value(),
        ) {
            let (section, leaf) = key;
            let text = if section.is_empty() {
                format!("name = \"t\"\n{leaf} = {value}\n")
            } else {
                format!("name = \"t\"\n[{section}]\n{leaf} = {value}\n")
            };
            match parse(&text) {
                Ok(s) => {
                    let back = toml::to_string(&s).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    prop_assert_eq!(parse(&back).map_err(|e| TestCaseError::fail(e.to_string()))?, s);
                }
                Err(e) => {
                    let e = e.to_string();
                    prop_assert!(e.contains(leaf), "{text:?}: {e}");
                }
            }
        }
    }
}
