//! The JSON road-network format, so users can bring their own road graphs.
//!
//! ```json
//! {
//!   "intersections": [ {"id": "A", "x_m": 0, "y_m": 0}, {"id": "B", "x_m": 250, "y_m": 0} ],
//!   "roads": [ {"id": "A-B", "from": "A", "to": "B", "length_m": 250,
//!               "free_flow_s": 18.0, "capacity": 4} ]
//! }
//! ```
//! A road is two-way (two directed links) unless `"oneway": true`. Optional
//! `"banned_turns": [{"from": "A", "via": "B", "to": "C"}]` forbids turns (arriving from A at
//! B, leaving for C; `network::turns`). `free_flow_s` defaults to
//! `length_m / free_flow_mps` and `capacity` to the scenario's default capacity. Unknown fields
//! are rejected, and every error names the offending element (see `docs/NETWORK_FORMAT.md`).

use super::ids::IntersectionId;
use super::network::{BannedTurn, Intersection, Network, NetworkError, RoadSpec};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use thiserror::Error;

/// A network file as written: what `agdrp network import` produces from a SUMO network and
/// what [`parse_network_json`] reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileNetwork {
    pub intersections: Vec<FileIntersection>,
    pub roads: Vec<FileRoad>,
    /// Turns a vehicle may not take (default: none, every turn allowed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub banned_turns: Vec<FileTurn>,
}

/// A banned turn of a [`FileNetwork`]: arriving from `from` at `via`, a vehicle may not leave
/// for `to` (intersection ids).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileTurn {
    pub from: String,
    pub via: String,
    pub to: String,
}

/// One intersection of a [`FileNetwork`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileIntersection {
    pub id: String,
    pub x_m: f64,
    pub y_m: f64,
}

/// One road of a [`FileNetwork`]: two-way unless `oneway`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileRoad {
    pub id: String,
    pub from: String,
    pub to: String,
    pub length_m: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub free_flow_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub capacity: Option<f64>,
    /// Only `from → to` can be driven (default: two-way).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub oneway: bool,
}

/// Why a network file could not be loaded.
#[derive(Debug, Error)]
pub enum NetworkFileError {
    #[error("malformed network JSON: {0}")]
    Json(serde_json::Error),
    #[error(transparent)]
    Invalid(#[from] NetworkError),
}

/// Defaults for fields a file may omit.
#[derive(Clone, Copy, Debug)]
pub struct NetworkDefaults {
    pub free_flow_mps: f64,
    pub capacity: f64,
}

/// Parses and validates a JSON network.
pub fn parse_network_json(
    text: &str,
    defaults: NetworkDefaults,
) -> Result<Network, NetworkFileError> {
    let file: FileNetwork = serde_json::from_str(text).map_err(NetworkFileError::Json)?;
    Ok(build_network(&file, defaults)?)
}

/// Validates a [`FileNetwork`] into a [`Network`] (defaults for the fields it leaves out).
pub fn build_network(
    file: &FileNetwork,
    defaults: NetworkDefaults,
) -> Result<Network, NetworkError> {
    let mut index: HashMap<&str, IntersectionId> = HashMap::new();
    let mut nodes = Vec::with_capacity(file.intersections.len());
    for (i, n) in file.intersections.iter().enumerate() {
        if index
            .insert(n.id.as_str(), IntersectionId::from_index(i))
            .is_some()
        {
            return Err(NetworkError::DuplicateIntersection(n.id.clone()));
        }
        nodes.push(Intersection {
            name: n.id.clone(),
            x_m: n.x_m,
            y_m: n.y_m,
        });
    }
    let mut roads = Vec::with_capacity(file.roads.len());
    for r in &file.roads {
        let end = |name: &str| {
            index
                .get(name)
                .copied()
                .ok_or_else(|| NetworkError::UnknownIntersection {
                    road: r.id.clone(),
                    intersection: name.to_string(),
                })
        };
        roads.push(RoadSpec {
            name: r.id.clone(),
            a: end(&r.from)?,
            b: end(&r.to)?,
            length_m: r.length_m,
            free_flow_s: r.free_flow_s.unwrap_or(r.length_m / defaults.free_flow_mps),
            capacity: r.capacity.unwrap_or(defaults.capacity),
            oneway: r.oneway,
        });
    }
    let mut banned = Vec::with_capacity(file.banned_turns.len());
    for t in &file.banned_turns {
        let end = |name: &str| {
            index
                .get(name)
                .copied()
                .ok_or_else(|| NetworkError::UnknownTurn {
                    turn: format!("{:?} → {:?} → {:?}", t.from, t.via, t.to),
                    problem: format!("there is no intersection {name:?}"),
                })
        };
        banned.push(BannedTurn {
            from: end(&t.from)?,
            via: end(&t.via)?,
            to: end(&t.to)?,
        });
    }
    Network::new(nodes, roads)?.with_banned_turns(&banned)
}

#[cfg(test)]
mod tests {
    use super::*;

    const D: NetworkDefaults = NetworkDefaults {
        free_flow_mps: 13.9,
        capacity: 4.0,
    };

    #[test]
    fn a_small_file_network_loads_with_defaults() {
        let net = parse_network_json(
            r#"{"intersections":[{"id":"A","x_m":0,"y_m":0},{"id":"B","x_m":250,"y_m":0},
                {"id":"C","x_m":250,"y_m":433}],
               "roads":[{"id":"AB","from":"A","to":"B","length_m":250},
                        {"id":"BC","from":"B","to":"C","length_m":433,"capacity":2}]}"#,
            D,
        )
        .unwrap();
        assert_eq!(net.num_links(), 4);
        assert!((net.links()[0].free_flow_s - 250.0 / 13.9).abs() < 1e-9);
        assert_eq!(net.links()[2].capacity, 2.0);
    }

    #[test]
    fn a_one_way_road_has_one_link_and_round_trips_through_the_file() {
        let text = r#"{"intersections":[{"id":"A","x_m":0,"y_m":0},{"id":"B","x_m":250,"y_m":0},
                {"id":"C","x_m":250,"y_m":250}],
               "roads":[{"id":"AB","from":"A","to":"B","length_m":250,"oneway":true},
                        {"id":"BC","from":"B","to":"C","length_m":250},
                        {"id":"CA","from":"C","to":"A","length_m":354,"oneway":true}]}"#;
        let net = parse_network_json(text, D).unwrap();
        assert_eq!(net.num_links(), 4);
        let file: FileNetwork = serde_json::from_str(text).unwrap();
        let again: FileNetwork =
            serde_json::from_str(&serde_json::to_string(&file).unwrap()).unwrap();
        assert_eq!(file, again);
        assert!(!serde_json::to_string(&file.roads[1])
            .unwrap()
            .contains("oneway"));
        // Without CA, nothing leads back to A.
        let dead_end = text.replace(
            r#",
                        {"id":"CA","from":"C","to":"A","length_m":354,"oneway":true}"#,
            "",
        );
        let e = parse_network_json(&dead_end, D).unwrap_err().to_string();
        assert!(e.contains("\"A\"") && e.contains("no way back"), "{e}");
    }

    #[test]
    fn banned_turns_load_round_trip_and_name_what_they_lack() {
        let text = r#"{"intersections":[{"id":"A","x_m":0,"y_m":0},{"id":"B","x_m":250,"y_m":0},
                {"id":"C","x_m":250,"y_m":250}],
               "roads":[{"id":"AB","from":"A","to":"B","length_m":250},
                        {"id":"BC","from":"B","to":"C","length_m":250},
                        {"id":"CA","from":"C","to":"A","length_m":354,"oneway":true}],
               "banned_turns":[{"from":"A","via":"B","to":"A"}]}"#;
        let net = parse_network_json(text, D).unwrap();
        assert_eq!(net.banned_turns().len(), 1);
        let (came, next) = net.banned_turns()[0];
        assert_eq!(
            (net.link_name(came), net.link_name(next)),
            ("A->B".into(), "B->A".into())
        );
        let file: FileNetwork = serde_json::from_str(text).unwrap();
        let again: FileNetwork =
            serde_json::from_str(&serde_json::to_string(&file).unwrap()).unwrap();
        assert_eq!(file, again);
        let plain = FileNetwork {
            banned_turns: vec![],
            ..file
        };
        assert!(!serde_json::to_string(&plain)
            .unwrap()
            .contains("banned_turns"));
        for (bad, needle) in [
            (
                r#"{"from":"A","via":"B","to":"Z"}"#,
                "no intersection \"Z\"",
            ),
            (r#"{"from":"A","via":"C","to":"B"}"#, "no link A->C"),
            (r#"{"from":"A","via":"B","to":"C","x":1}"#, "unknown field"),
        ] {
            let t = text.replace(r#"{"from":"A","via":"B","to":"A"}"#, bad);
            let e = parse_network_json(&t, D).unwrap_err().to_string();
            assert!(e.contains(needle), "{needle}: {e}");
        }
    }

    #[test]
    fn file_errors_name_the_offending_element() {
        let cases = [
            (r#"{"intersections":[],"roads":[]}"#, "no intersections"),
            (
                r#"{"intersections":[{"id":"A","x_m":0,"y_m":0}],"roads":[],"extra":1}"#,
                "extra",
            ),
            (
                r#"{"intersections":[{"id":"A","x_m":0,"y_m":0},{"id":"A","x_m":1,"y_m":0}],"roads":[]}"#,
                "\"A\"",
            ),
            (
                r#"{"intersections":[{"id":"A","x_m":0,"y_m":0}],"roads":[{"id":"r","from":"A","to":"Z","length_m":1}]}"#,
                "\"Z\"",
            ),
            (
                r#"{"intersections":[{"id":"A","x_m":0,"y_m":0},{"id":"B","x_m":1,"y_m":0}],"roads":[{"id":"r9","from":"A","to":"B","length_m":0}]}"#,
                "\"r9\"",
            ),
            (r#"{"intersections": [ {"id": "A""#, "malformed"),
        ];
        for (text, needle) in cases {
            let msg = parse_network_json(text, D).unwrap_err().to_string();
            assert!(msg.contains(needle), "{msg:?} should mention {needle:?}");
        }
    }

    use proptest::prelude::*;
    use serde_json::json;

    /// JSON numbers: ordinary, edge and out-of-range ones (JSON has no NaN or infinity).
    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(f64::MIN_POSITIVE),
            Just(f64::MAX),
            -10.0f64..10.0,
            1.0f64..2000.0,
        ]
    }

    /// Networks of the format's shape with arbitrary ids, references and numbers.
    fn file_network() -> impl Strategy<Value = serde_json::Value> {
        let node = ("[A-E]", number(), number())
            .prop_map(|(id, x, y)| json!({"id": id, "x_m": x, "y_m": y}));
        let road = (
            "[a-e]",
            "[A-F]",
            "[A-F]",
            number(),
            proptest::option::of(number()),
            proptest::option::of(number()),
            proptest::option::of(any::<bool>()),
        )
            .prop_map(|(id, from, to, l, ff, cap, oneway)| {
                let mut r = json!({"id": id, "from": from, "to": to, "length_m": l});
                if let Some(o) = oneway {
                    r["oneway"] = json!(o);
                }
                if let Some(ff) = ff {
                    r["free_flow_s"] = json!(ff);
                }
                if let Some(cap) = cap {
                    r["capacity"] = json!(cap);
                }
                r
            });
        (
            proptest::collection::vec(node, 0..6),
            proptest::collection::vec(road, 0..8),
        )
            .prop_map(|(n, r)| json!({"intersections": n, "roads": r}))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_text_is_a_network_or_an_error_never_a_panic(text in any::<String>()) {
            if let Err(e) = parse_network_json(&text, D) {
                prop_assert!(!e.to_string().is_empty());
            }
        }

        #[test]
        fn an_accepted_file_network_keeps_every_rule_of_the_format(v in file_network()) {
            let text = v.to_string();
            match parse_network_json(&text, D) {
                Ok(net) => {
                    prop_assert!(net.num_intersections() > 0);
                    for (i, m) in net.intersections().iter().enumerate() {
                        prop_assert_eq!(net.intersection_by_name(&m.name).map(|m| m.index()), Some(i));
                    }
                    for l in net.links() {
                        prop_assert!(l.length_m.is_finite() && l.length_m > 0.0, "{text}");
                        prop_assert!(l.free_flow_s.is_finite() && l.free_flow_s > 0.0, "{text}");
                        prop_assert!(l.capacity.is_finite() && l.capacity > 0.0, "{text}");
                        prop_assert_ne!(l.from, l.to);
                    }
                    // Strongly connected: every intersection reaches every other.
                    let ft: Vec<f64> = net.links().iter().map(|l| l.free_flow_s).collect();
                    let mut d = crate::model::routing::Dijkstra::default();
                    for m in 0..net.num_intersections() {
                        let to = d.costs_to(&net, IntersectionId::from_index(m), &ft);
                        prop_assert!(to.iter().all(|c| c.is_finite()), "{text}");
                    }
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
        }

        #[test]
        fn a_chain_of_roads_along_an_axis_loads_with_every_name_resolving(
            lengths in proptest::collection::vec(1.0f64..1000.0, 1..10),
        ) {
            let mut x = 0.0;
            let mut nodes = vec![json!({"id": "n0", "x_m": 0.0, "y_m": 0.0})];
            let mut roads = Vec::new();
            for (i, l) in lengths.iter().enumerate() {
                x += l;
                nodes.push(json!({"id": format!("n{}", i + 1), "x_m": x, "y_m": 0.0}));
                roads.push(json!({"id": format!("r{i}"), "from": format!("n{i}"), "to": format!("n{}", i + 1), "length_m": l}));
            }
            let text = json!({"intersections": nodes, "roads": roads}).to_string();
            let net = parse_network_json(&text, D).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(net.num_links(), 2 * lengths.len());
            for i in 0..=lengths.len() {
                let name = format!("n{i}");
                prop_assert!(net.intersection_by_name(&name).is_some(), "{}", name);
            }
        }
    }
}
