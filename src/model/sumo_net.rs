//! SUMO road networks in (issue #26 §2): a `.net.xml` (or `.net.xml.gz`) read natively into
//! the project's own network description ([`FileNetwork`]), which `agdrp network import`
//! writes as JSON and scenarios load like any network file.
//!
//! - Junctions become intersections (their `x`, `y`: SUMO's coordinates are metres with y
//!   northwards, as the model's); internal junctions, and junctions no normal edge touches,
//!   are dropped.
//! - Normal edges (no `function`, or `normal`) become links: length and speed from their
//!   lanes (the first lane's length, the fastest lane's speed), capacity `lanes × capacity per
//!   lane` (the scenario's `network.capacity` read per lane). Internal, crossing, walking-area
//!   and connector edges are dropped.
//! - The model's roads are two-way (until #26 §1): an edge and its reverse become one road,
//!   named after the smaller id, with the two directions' mean length, free-flow time and
//!   capacity. A one-way edge, or two edges between the same junctions in one direction, is
//!   refused naming them; so is a junction with two roads in one compass direction
//!   ([`super::network::NetworkError::DirectionClash`]).
//! - Connections say which turns exist. The model lets a vehicle leave an intersection by any
//!   link (turn restrictions are #26 §1 as well), so the import counts the turns SUMO does not
//!   have ([`SumoImport::turns_without_connection`]) instead of enforcing them; a connection
//!   naming an edge the file lacks is refused.
//!
//! Pure: bytes in, a description out (gzip is recognised by its magic bytes).

use super::network_json::{FileIntersection, FileNetwork, FileRoad};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::Read;
use thiserror::Error;

/// Why a SUMO network could not be read; every variant names the element.
#[derive(Debug, Error)]
pub enum SumoNetError {
    #[error(transparent)]
    File(#[from] XmlFileError),
    #[error("not a SUMO network: the root element is <{0}>, expected <net>")]
    NotANet(String),
    #[error("the network has no normal edges")]
    NoEdges,
    #[error("<{element} id={id:?}>: attribute {attribute:?} {problem}")]
    Attribute {
        element: &'static str,
        id: String,
        attribute: &'static str,
        problem: String,
    },
    #[error("edge {edge:?}: its {end} junction {junction:?} is not in the file")]
    DanglingEdge {
        edge: String,
        end: &'static str,
        junction: String,
    },
    #[error("edge {0:?} has no lanes")]
    NoLanes(String),
    #[error("edge {edge:?} runs from {from:?} to {to:?} with no edge back: one-way streets need #26 §1 (the model's roads are two-way)")]
    OneWay {
        edge: String,
        from: String,
        to: String,
    },
    #[error("edges {a:?} and {b:?} both run from {from:?} to {to:?}: the model holds one road per pair of junctions")]
    Parallel {
        a: String,
        b: String,
        from: String,
        to: String,
    },
    #[error("connection from {from:?} to {to:?}: edge {missing:?} is not in the file")]
    DanglingConnection {
        from: String,
        to: String,
        missing: String,
    },
}

/// A SUMO network as the model takes it.
#[derive(Clone, Debug, PartialEq)]
pub struct SumoImport {
    pub network: FileNetwork,
    /// Normal edges read (each road is two of them).
    pub edges: usize,
    /// (incoming, outgoing) link pairs at a junction that SUMO has no connection for: turns
    /// the model allows and SUMO does not (U-turns, mostly), until #26 §1 restricts them.
    pub turns_without_connection: usize,
}

struct Edge {
    id: String,
    from: String,
    to: String,
    length_m: f64,
    speed_mps: f64,
    lanes: usize,
}

fn number(
    node: roxmltree::Node,
    element: &'static str,
    id: &str,
    attribute: &'static str,
) -> Result<f64, SumoNetError> {
    let v = attr(node, element, id, attribute)?;
    v.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| SumoNetError::Attribute {
            element,
            id: id.to_owned(),
            attribute,
            problem: format!("is not a finite number: {v:?}"),
        })
}

fn attr<'a>(
    node: roxmltree::Node<'a, '_>,
    element: &'static str,
    id: &str,
    attribute: &'static str,
) -> Result<&'a str, SumoNetError> {
    node.attribute(attribute)
        .ok_or_else(|| SumoNetError::Attribute {
            element,
            id: id.to_owned(),
            attribute,
            problem: "is missing".to_owned(),
        })
}

/// Why a SUMO file's bytes are not an XML document (networks and trips alike).
#[derive(Debug, Error)]
pub enum XmlFileError {
    #[error("not a gzip file that decompresses: {0}")]
    Gzip(#[source] std::io::Error),
    #[error("not UTF-8 XML: {0}")]
    Utf8(#[source] std::str::Utf8Error),
    #[error("not XML: {0}")]
    Xml(#[source] roxmltree::Error),
}

/// The text of a SUMO XML file: `bytes` decompressed if they are gzip (by the magic bytes, as
/// SUMO reads `.gz` files), as UTF-8. For every SUMO file read (networks, trips); parse it
/// with [`parse_xml`].
pub fn xml_text(bytes: &[u8]) -> Result<Cow<'_, str>, XmlFileError> {
    if !bytes.starts_with(&[0x1f, 0x8b]) {
        return std::str::from_utf8(bytes)
            .map(Cow::Borrowed)
            .map_err(XmlFileError::Utf8);
    }
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(bytes)
        .read_to_end(&mut out)
        .map_err(XmlFileError::Gzip)?;
    String::from_utf8(out)
        .map(Cow::Owned)
        .map_err(|e| XmlFileError::Utf8(e.utf8_error()))
}

/// [`xml_text`]'s text as an XML document.
pub fn parse_xml(text: &str) -> Result<roxmltree::Document<'_>, XmlFileError> {
    roxmltree::Document::parse(text).map_err(XmlFileError::Xml)
}

/// Reads a `.net.xml` (plain or gzip) into the model's network description;
/// `capacity_per_lane` is the BPR capacity C of one lane.
pub fn read_sumo_net(bytes: &[u8], capacity_per_lane: f64) -> Result<SumoImport, SumoNetError> {
    let text = xml_text(bytes)?;
    let doc = parse_xml(&text)?;
    let root = doc.root_element();
    if root.tag_name().name() != "net" {
        return Err(SumoNetError::NotANet(root.tag_name().name().to_owned()));
    }
    let mut junctions: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    let mut edges: Vec<Edge> = Vec::new();
    let mut all_edges: HashSet<String> = HashSet::new();
    let mut connections: Vec<(String, String)> = Vec::new();
    for node in root.children().filter(|n| n.is_element()) {
        match node.tag_name().name() {
            "junction" => {
                let id = attr(node, "junction", "?", "id")?.to_owned();
                if node.attribute("type") == Some("internal") {
                    continue;
                }
                let x = number(node, "junction", &id, "x")?;
                let y = number(node, "junction", &id, "y")?;
                junctions.insert(id, (x, y));
            }
            "edge" => {
                let id = attr(node, "edge", "?", "id")?.to_owned();
                all_edges.insert(id.clone());
                if !matches!(node.attribute("function"), None | Some("normal")) {
                    continue;
                }
                let from = attr(node, "edge", &id, "from")?.to_owned();
                let to = attr(node, "edge", &id, "to")?.to_owned();
                let (mut length_m, mut speed_mps, mut lanes) = (None, 0f64, 0usize);
                for lane in node.children().filter(|n| n.has_tag_name("lane")) {
                    let lid = lane.attribute("id").unwrap_or("?").to_owned();
                    let len = number(lane, "lane", &lid, "length")?;
                    let speed = number(lane, "lane", &lid, "speed")?;
                    for (a, v) in [("length", len), ("speed", speed)] {
                        if v <= 0.0 {
                            return Err(SumoNetError::Attribute {
                                element: "lane",
                                id: lid,
                                attribute: a,
                                problem: format!("must be positive, got {v}"),
                            });
                        }
                    }
                    length_m.get_or_insert(len);
                    speed_mps = speed_mps.max(speed);
                    lanes += 1;
                }
                let Some(length_m) = length_m else {
                    return Err(SumoNetError::NoLanes(id));
                };
                edges.push(Edge {
                    id,
                    from,
                    to,
                    length_m,
                    speed_mps,
                    lanes,
                });
            }
            "connection" => {
                let from = attr(node, "connection", "?", "from")?.to_owned();
                let to = attr(node, "connection", &from, "to")?.to_owned();
                connections.push((from, to));
            }
            _ => {}
        }
    }
    if edges.is_empty() {
        return Err(SumoNetError::NoEdges);
    }
    // Each direction once, then each road from its two directions.
    let mut by_pair: HashMap<(&str, &str), &Edge> = HashMap::new();
    for e in &edges {
        for (end, j) in [("from", &e.from), ("to", &e.to)] {
            if !junctions.contains_key(j) {
                return Err(SumoNetError::DanglingEdge {
                    edge: e.id.clone(),
                    end,
                    junction: j.clone(),
                });
            }
        }
        if let Some(prev) = by_pair.insert((e.from.as_str(), e.to.as_str()), e) {
            return Err(SumoNetError::Parallel {
                a: prev.id.clone(),
                b: e.id.clone(),
                from: e.from.clone(),
                to: e.to.clone(),
            });
        }
    }
    let mut roads = Vec::new();
    let mut used: HashSet<&str> = HashSet::new();
    let mut sorted: Vec<&Edge> = edges.iter().collect();
    sorted.sort_by(|a, b| a.id.cmp(&b.id));
    for e in sorted {
        let Some(back) = by_pair.get(&(e.to.as_str(), e.from.as_str())) else {
            return Err(SumoNetError::OneWay {
                edge: e.id.clone(),
                from: e.from.clone(),
                to: e.to.clone(),
            });
        };
        if e.id > back.id {
            continue; // the road is named, and was made, by the smaller id
        }
        used.insert(e.from.as_str());
        used.insert(e.to.as_str());
        let mean = |a: f64, b: f64| (a + b) / 2.0;
        roads.push(FileRoad {
            id: e.id.clone(),
            from: e.from.clone(),
            to: e.to.clone(),
            length_m: mean(e.length_m, back.length_m),
            free_flow_s: Some(mean(
                e.length_m / e.speed_mps,
                back.length_m / back.speed_mps,
            )),
            capacity: Some(capacity_per_lane * mean(e.lanes as f64, back.lanes as f64)),
        });
    }
    let intersections = junctions
        .iter()
        .filter(|(id, _)| used.contains(id.as_str()))
        .map(|(id, &(x_m, y_m))| FileIntersection {
            id: id.clone(),
            x_m,
            y_m,
        })
        .collect();
    for (from, to) in &connections {
        for e in [from, to] {
            if !all_edges.contains(e) {
                return Err(SumoNetError::DanglingConnection {
                    from: from.clone(),
                    to: to.clone(),
                    missing: e.clone(),
                });
            }
        }
    }
    // Turns: at each junction, every (incoming, outgoing) pair the model allows.
    let have: HashSet<(&str, &str)> = connections
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let mut leaving: HashMap<&str, Vec<&Edge>> = HashMap::new();
    for e in &edges {
        leaving.entry(e.from.as_str()).or_default().push(e);
    }
    let mut turns_without_connection = 0;
    for inc in &edges {
        for out in leaving.get(inc.to.as_str()).into_iter().flatten() {
            if !have.contains(&(inc.id.as_str(), out.id.as_str())) {
                turns_without_connection += 1;
            }
        }
    }
    Ok(SumoImport {
        network: FileNetwork {
            intersections,
            roads,
        },
        edges: edges.len(),
        turns_without_connection,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three junctions in an L, two-way edges, one lane each but two on A-B, every turn but
    /// the U-turns connected.
    fn net(extra: &str, edges: &str) -> String {
        format!(
            r#"<?xml version="1.0"?><net version="1.20">
  <edge id=":B_0" function="internal"><lane id=":B_0_0" index="0" speed="5" length="3"/></edge>
  {edges}
  <junction id="A" type="dead_end" x="0" y="0"/>
  <junction id="B" type="priority" x="100" y="0"/>
  <junction id="C" type="dead_end" x="100" y="200"/>
  <junction id=":B_0_0" type="internal" x="100" y="0"/>
  <connection from="AB" to="BC" fromLane="0" toLane="0"/>
  <connection from="CB" to="BA" fromLane="0" toLane="0"/>
  {extra}
</net>"#
        )
    }
    const EDGES: &str = r#"<edge id="AB" from="A" to="B"><lane id="AB_0" index="0" speed="10" length="100"/><lane id="AB_1" index="1" speed="12" length="100"/></edge>
  <edge id="BA" from="B" to="A"><lane id="BA_0" index="0" speed="10" length="100"/><lane id="BA_1" index="1" speed="10" length="100"/></edge>
  <edge id="BC" from="B" to="C"><lane id="BC_0" index="0" speed="10" length="200"/></edge>
  <edge id="CB" from="C" to="B"><lane id="CB_0" index="0" speed="10" length="200"/></edge>"#;

    #[test]
    fn a_small_two_way_net_becomes_roads_with_lanes_speeds_and_lengths() {
        let i = read_sumo_net(net("", EDGES).as_bytes(), 4.0).unwrap();
        assert_eq!(i.edges, 4);
        let ids: Vec<&str> = i
            .network
            .intersections
            .iter()
            .map(|n| n.id.as_str())
            .collect();
        assert_eq!(ids, ["A", "B", "C"], "internal junctions dropped");
        assert_eq!(i.network.roads.len(), 2);
        let ab = &i.network.roads[0];
        assert_eq!(
            (ab.id.as_str(), ab.from.as_str(), ab.to.as_str()),
            ("AB", "A", "B")
        );
        assert_eq!(ab.capacity, Some(8.0), "two lanes × 4");
        // 100 m at the fastest lane's 12 m/s one way, 10 m/s back: the mean.
        assert!((ab.free_flow_s.unwrap() - (100.0 / 12.0 + 10.0) / 2.0).abs() < 1e-9);
        // Turns: at B, AB→BA and CB→BC (U-turns) have no connection; at the dead ends, BA→AB
        // and BC→CB neither.
        assert_eq!(i.turns_without_connection, 4);
        let d = super::super::network_json::NetworkDefaults {
            free_flow_mps: 13.9,
            capacity: 4.0,
        };
        let built = super::super::network_json::build_network(&i.network, d).unwrap();
        assert_eq!(built.num_links(), 4);
    }

    #[test]
    fn a_gzipped_net_reads_the_same() {
        use std::io::Write;
        let text = net("", EDGES);
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(text.as_bytes()).unwrap();
        let gz = gz.finish().unwrap();
        assert_eq!(
            read_sumo_net(&gz, 4.0).unwrap(),
            read_sumo_net(text.as_bytes(), 4.0).unwrap()
        );
    }

    #[test]
    fn bad_nets_are_refused_naming_the_element() {
        let one_way = EDGES.replace(r#"<edge id="CB" from="C" to="B"><lane id="CB_0" index="0" speed="10" length="200"/></edge>"#, "");
        let zero = EDGES.replace(
            r#"speed="10" length="200"/></edge>
  <edge id="CB""#,
            r#"speed="10" length="0"/></edge>
  <edge id="CB""#,
        );
        let dangling = EDGES.replace(r#"from="C" to="B""#, r#"from="D" to="B""#);
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (b"not xml at all".to_vec(), "not XML"),
            (b"<html/>".to_vec(), "<html>"),
            (net("", "").into_bytes(), "no normal edges"),
            (net("", &one_way).into_bytes(), "\"BC\""),
            (net("", &zero).into_bytes(), "\"BC_0\""),
            (net("", &dangling).into_bytes(), "\"D\""),
            (
                net(r#"<connection from="AB" to="XY"/>"#, EDGES).into_bytes(),
                "\"XY\"",
            ),
            (vec![0x1f, 0x8b, 0, 1, 2], "gzip"),
        ];
        for (bytes, needle) in cases {
            let e = read_sumo_net(&bytes, 4.0).unwrap_err().to_string();
            assert!(e.contains(needle), "{needle}: {e}");
        }
    }

    proptest::proptest! {
        /// Any bytes, and any damage to a real net: a network or an error, never a panic.
        #[test]
        fn any_bytes_read_as_a_network_or_an_error(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..400)) {
            let _ = read_sumo_net(&bytes, 4.0);
        }

        #[test]
        fn a_damaged_net_reads_or_is_refused(cut in 0usize..2000, junk in "[<>\"=a-z0-9 /]{0,12}") {
            let text = net("", EDGES);
            let cut = cut.min(text.len());
            let mut damaged = text.as_bytes()[..cut].to_vec();
            damaged.extend_from_slice(junk.as_bytes());
            damaged.extend_from_slice(&text.as_bytes()[cut..]);
            if let Ok(i) = read_sumo_net(&damaged, 4.0) {
                let d = super::super::network_json::NetworkDefaults { free_flow_mps: 13.9, capacity: 4.0 };
                let _ = super::super::network_json::build_network(&i.network, d);
            }
        }
    }
}
