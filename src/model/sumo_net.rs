//! SUMO road networks in (issue #26 §2): a `.net.xml` (or `.net.xml.gz`) read natively into
//! the project's own network description ([`FileNetwork`]), which `agdrp network import`
//! writes as JSON and scenarios load like any network file.
//!
//! - Junctions become intersections (their `x`, `y`: SUMO's coordinates are metres with y
//!   northwards, as the model's); internal junctions, and junctions no kept edge touches,
//!   are dropped.
//! - Normal edges (no `function`, or `normal`) that cars may use become links: a lane counts
//!   if it admits SUMO's `passenger` class (its `allow`/`disallow`); length and speed from those
//!   lanes (the first one's length, the fastest one's speed), capacity `lanes × capacity per
//!   lane` (the scenario's `network.capacity` read per lane). Internal, crossing, walking-area
//!   and connector edges, edges no car may use, and loops are dropped.
//! - An edge and its reverse become one two-way road, named after the smaller id, with the two
//!   directions' mean length, free-flow time and capacity (so a grid imports as the model's
//!   grids are built); an edge with no edge back becomes a one-way road. Two edges between the
//!   same junctions in one direction (a split carriageway) become one link: the faster one's
//!   length and time, the lanes of both.
//! - Connections say which turns exist: a turn from one kept edge onto the next is allowed if
//!   some connection joins a car lane of the one to a car lane of the other (of any edge
//!   merged into either), and banned otherwise ([`FileNetwork::banned_turns`]), so a next hop
//!   is only ever a real connection. A connection naming an edge the file lacks is refused.
//! - Only the largest strongly connected part of the *turn* graph is kept (every kept edge
//!   reaches every other by allowed turns), so no trip is stranded: OpenStreetMap extracts end
//!   in one-way stubs at their border, and a dead end without a turnaround traps whoever
//!   enters it. What was dropped is counted ([`SumoImport`]).
//!
//! Pure: bytes in, a description out (gzip is recognised by its magic bytes).

use super::network_json::{FileIntersection, FileNetwork, FileRoad, FileTurn};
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
    #[error("connection from {from:?} to {to:?}: the edges do not meet (they end and start at junctions {junctions})")]
    ConnectionApart {
        from: String,
        to: String,
        junctions: String,
    },
    #[error("connection from {from:?} to {to:?}: edge {missing:?} is not in the file")]
    DanglingConnection {
        from: String,
        to: String,
        missing: String,
    },
}

/// A SUMO network as the model takes it, and what of it the model left out.
#[derive(Clone, Debug, PartialEq)]
pub struct SumoImport {
    pub network: FileNetwork,
    /// Normal edges read.
    pub edges: usize,
    /// Normal edges left out because no lane of theirs admits cars (`passenger`).
    pub edges_not_for_cars: usize,
    /// Edges merged into another between the same two junctions in the same direction.
    pub edges_merged: usize,
    /// Loops (an edge from a junction to itself), left out.
    pub loops: usize,
    /// Junctions and car edges (after merging) outside the largest strongly connected part
    /// of the turn graph, left out.
    pub junctions_unreachable: usize,
    pub edges_unreachable: usize,
    /// Roads that are one-way (an edge with none back).
    pub one_way_roads: usize,
    /// Turns (an incoming and an outgoing kept link at a junction) that SUMO has no car
    /// connection for, banned in the network ([`FileNetwork::banned_turns`]).
    pub turns_banned: usize,
}

struct Edge {
    id: String,
    from: String,
    to: String,
    length_m: f64,
    speed_mps: f64,
    lanes: usize,
    /// The `index` of each lane that admits cars.
    car_lanes: Vec<String>,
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

/// A lane admits SUMO's `passenger` class: named in `allow` (or `allow="all"`), else not named
/// in `disallow` (nor `disallow="all"`).
fn admits_cars(lane: roxmltree::Node) -> bool {
    let names = |v: &str| v.split_whitespace().any(|c| c == "passenger" || c == "all");
    match (lane.attribute("allow"), lane.attribute("disallow")) {
        (Some(allow), _) => names(allow),
        (None, Some(disallow)) => !names(disallow),
        (None, None) => true,
    }
}

/// A normal edge's car lanes: `None` when it has lanes but none for cars.
fn read_edge(node: roxmltree::Node, id: String) -> Result<Option<Edge>, SumoNetError> {
    let from = attr(node, "edge", &id, "from")?.to_owned();
    let to = attr(node, "edge", &id, "to")?.to_owned();
    let (mut length_m, mut speed_mps, mut lanes, mut any) = (None, 0f64, 0usize, false);
    let mut car_lanes = Vec::new();
    for lane in node.children().filter(|n| n.has_tag_name("lane")) {
        any = true;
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
        if !admits_cars(lane) {
            continue;
        }
        length_m.get_or_insert(len);
        speed_mps = speed_mps.max(speed);
        lanes += 1;
        car_lanes.push(lane.attribute("index").unwrap_or("").to_owned());
    }
    if !any {
        return Err(SumoNetError::NoLanes(id));
    }
    Ok(length_m.map(|length_m| Edge {
        id,
        from,
        to,
        length_m,
        speed_mps,
        lanes,
        car_lanes,
    }))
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
    // (from edge, to edge, fromLane, toLane).
    let mut connections: Vec<(String, String, Option<String>, Option<String>)> = Vec::new();
    let (mut normal, mut not_for_cars) = (0, 0);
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
                normal += 1;
                match read_edge(node, id)? {
                    Some(e) => edges.push(e),
                    None => not_for_cars += 1,
                }
            }
            "connection" => {
                let from = attr(node, "connection", "?", "from")?.to_owned();
                let to = attr(node, "connection", &from, "to")?.to_owned();
                let lane = |a| node.attribute(a).map(str::to_owned);
                connections.push((from, to, lane("fromLane"), lane("toLane")));
            }
            _ => {}
        }
    }
    if normal == 0 {
        return Err(SumoNetError::NoEdges);
    }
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
    }
    for (from, to, _, _) in &connections {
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
    let loops = edges.iter().filter(|e| e.from == e.to).count();
    edges.retain(|e| e.from != e.to);
    let touched: HashSet<String> = edges
        .iter()
        .flat_map(|e| [e.from.clone(), e.to.clone()])
        .collect();
    let car_turns = car_turns(&edges, &connections)?;
    let (mut links, edges_merged, merged_into) = merge_parallel(edges);
    // Allowed turns between merged links.
    let turns: HashSet<(usize, usize)> = car_turns
        .iter()
        .map(|(a, b)| (merged_into[a.as_str()], merged_into[b.as_str()]))
        .collect();
    let keep = largest_strongly_connected(links.len(), &turns);
    let edges_unreachable = keep.iter().filter(|k| !**k).count();
    let mut index = Vec::with_capacity(links.len());
    let mut kept = 0;
    for &k in &keep {
        index.push(if k { Some(kept) } else { None });
        kept += k as usize;
    }
    let turns: HashSet<(usize, usize)> = turns
        .iter()
        .filter_map(|&(a, b)| Some((index[a]?, index[b]?)))
        .collect();
    let mut k = keep.iter();
    links.retain(|_| *k.next().unwrap_or(&false));
    let kept_junctions: HashSet<&str> = links
        .iter()
        .flat_map(|e| [e.from.as_str(), e.to.as_str()])
        .collect();
    let junctions_unreachable = touched
        .iter()
        .filter(|j| !kept_junctions.contains(j.as_str()))
        .count();
    let banned_turns = banned_turns(&links, &turns);
    let roads = pair_roads(&links, capacity_per_lane);
    if roads.is_empty() {
        return Err(SumoNetError::NoEdges);
    }
    let intersections = junctions
        .iter()
        .filter(|(id, _)| kept_junctions.contains(id.as_str()))
        .map(|(id, &(x_m, y_m))| FileIntersection {
            id: id.clone(),
            x_m,
            y_m,
        })
        .collect();
    Ok(SumoImport {
        one_way_roads: roads.iter().filter(|r| r.oneway).count(),
        turns_banned: banned_turns.len(),
        network: FileNetwork {
            intersections,
            roads,
            banned_turns,
        },
        edges: normal,
        edges_not_for_cars: not_for_cars,
        edges_merged,
        loops,
        junctions_unreachable,
        edges_unreachable,
    })
}

/// The (from, to) car edges some connection joins by a car lane of each (a connection without
/// lane attributes counts). A connection between two car edges that do not meet at a junction
/// is refused.
fn car_turns(
    edges: &[Edge],
    connections: &[(String, String, Option<String>, Option<String>)],
) -> Result<HashSet<(String, String)>, SumoNetError> {
    let by_id: HashMap<&str, &Edge> = edges.iter().map(|e| (e.id.as_str(), e)).collect();
    let car = |edge: &str, lane: &Option<String>| {
        by_id
            .get(edge)
            .is_some_and(|e| lane.as_ref().is_none_or(|x| e.car_lanes.contains(x)))
    };
    let mut turns = HashSet::new();
    for (a, b, la, lb) in connections {
        if !(car(a, la) && car(b, lb)) {
            continue;
        }
        let (ea, eb) = (by_id[a.as_str()], by_id[b.as_str()]);
        if ea.to != eb.from {
            return Err(SumoNetError::ConnectionApart {
                from: a.clone(),
                to: b.clone(),
                junctions: format!("{} and {}", ea.to, eb.from),
            });
        }
        turns.insert((a.clone(), b.clone()));
    }
    Ok(turns)
}

/// The turns between kept links (indices into `links`) that `turns` does not allow, as the
/// file names them (from, via, to junctions), sorted.
fn banned_turns(links: &[Edge], turns: &HashSet<(usize, usize)>) -> Vec<FileTurn> {
    let mut leaving: HashMap<&str, Vec<usize>> = HashMap::new();
    for (i, e) in links.iter().enumerate() {
        leaving.entry(e.from.as_str()).or_default().push(i);
    }
    let mut banned = Vec::new();
    for (a, inc) in links.iter().enumerate() {
        for &b in leaving.get(inc.to.as_str()).into_iter().flatten() {
            if !turns.contains(&(a, b)) {
                banned.push(FileTurn {
                    from: inc.from.clone(),
                    via: inc.to.clone(),
                    to: links[b].to.clone(),
                });
            }
        }
    }
    banned.sort();
    banned
}

/// One edge per ordered pair of junctions, in edge-id order: parallel edges merge into the
/// smallest id, with the faster one's length and speed and the lanes of all. Returns the
/// edges, how many were merged away, and the index each edge id went into.
fn merge_parallel(mut edges: Vec<Edge>) -> (Vec<Edge>, usize, HashMap<String, usize>) {
    edges.sort_by(|a, b| a.id.cmp(&b.id));
    let n = edges.len();
    let mut at: HashMap<(String, String), usize> = HashMap::new();
    let mut out: Vec<Edge> = Vec::with_capacity(n);
    let mut into = HashMap::with_capacity(n);
    for e in edges {
        match at.get(&(e.from.clone(), e.to.clone())) {
            Some(&i) => {
                into.insert(e.id.clone(), i);
                let m = &mut out[i];
                if e.length_m / e.speed_mps < m.length_m / m.speed_mps {
                    (m.length_m, m.speed_mps) = (e.length_m, e.speed_mps);
                }
                m.lanes += e.lanes;
            }
            None => {
                at.insert((e.from.clone(), e.to.clone()), out.len());
                into.insert(e.id.clone(), out.len());
                out.push(e);
            }
        }
    }
    let merged = n - out.len();
    (out, merged, into)
}

/// Which of `n` nodes belong to the largest strongly connected part of the graph with `arcs`
/// (Kosaraju; ties go to the part found first in node order).
fn largest_strongly_connected(n: usize, arcs: &HashSet<(usize, usize)>) -> Vec<bool> {
    let (mut fwd, mut back) = (vec![Vec::new(); n], vec![Vec::new(); n]);
    let mut sorted: Vec<_> = arcs.iter().copied().collect();
    sorted.sort_unstable();
    for (a, b) in sorted {
        fwd[a].push(b);
        back[b].push(a);
    }
    // Pass 1: finishing order of a depth-first search along the arcs.
    let mut order = Vec::with_capacity(n);
    let mut seen = vec![false; n];
    for s in 0..n {
        if seen[s] {
            continue;
        }
        seen[s] = true;
        let mut stack = vec![(s, 0usize)];
        while let Some((v, i)) = stack.pop() {
            if let Some(&w) = fwd[v].get(i) {
                stack.push((v, i + 1));
                if !seen[w] {
                    seen[w] = true;
                    stack.push((w, 0));
                }
            } else {
                order.push(v);
            }
        }
    }
    // Pass 2: against the arcs, latest finisher first; each search is one part.
    let mut part = vec![usize::MAX; n];
    let mut sizes = Vec::new();
    for &s in order.iter().rev() {
        if part[s] != usize::MAX {
            continue;
        }
        let id = sizes.len();
        let mut size = 0;
        let mut stack = vec![s];
        part[s] = id;
        while let Some(v) = stack.pop() {
            size += 1;
            for &w in &back[v] {
                if part[w] == usize::MAX {
                    part[w] = id;
                    stack.push(w);
                }
            }
        }
        sizes.push(size);
    }
    // A part of one node has no way on (a link never turns onto itself): never the one kept.
    let best = (0..sizes.len())
        .filter(|&p| sizes[p] > 1)
        .max_by_key(|&p| (sizes[p], std::cmp::Reverse(p)));
    (0..n).map(|v| Some(part[v]) == best).collect()
}

/// Roads from one-edge-per-pair links: an edge and its reverse make a two-way road named
/// after the smaller id (the directions' means); an edge with none back is a one-way road.
fn pair_roads(links: &[Edge], capacity_per_lane: f64) -> Vec<FileRoad> {
    let by_pair: HashMap<(&str, &str), &Edge> = links
        .iter()
        .map(|e| ((e.from.as_str(), e.to.as_str()), e))
        .collect();
    let mut roads = Vec::new();
    for e in links {
        let ff = |e: &Edge| e.length_m / e.speed_mps;
        let road = match by_pair.get(&(e.to.as_str(), e.from.as_str())) {
            Some(back) if e.id > back.id => continue, // made by the smaller id
            Some(back) => {
                let mean = |a: f64, b: f64| (a + b) / 2.0;
                FileRoad {
                    id: e.id.clone(),
                    from: e.from.clone(),
                    to: e.to.clone(),
                    length_m: mean(e.length_m, back.length_m),
                    free_flow_s: Some(mean(ff(e), ff(back))),
                    capacity: Some(capacity_per_lane * mean(e.lanes as f64, back.lanes as f64)),
                    oneway: false,
                }
            }
            None => FileRoad {
                id: e.id.clone(),
                from: e.from.clone(),
                to: e.to.clone(),
                length_m: e.length_m,
                free_flow_s: Some(ff(e)),
                capacity: Some(capacity_per_lane * e.lanes as f64),
                oneway: true,
            },
        };
        roads.push(road);
    }
    roads
}

#[cfg(test)]
mod tests;
