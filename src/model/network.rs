//! The road network: intersections joined by roads, each one directed link (one-way) or two
//! (two-way).
//!
//! A [`Network`] is built once (from the 3GPP TR 36.885 Annex A grid builder, from a JSON file
//! or a SUMO network, see [`super::network_json`] and [`super::sumo_net`]) and is immutable
//! afterwards; it is validated on construction so every other module can index it without
//! checks: ids are dense, lengths are positive and finite, at most one link joins an ordered
//! pair of intersections, and the graph is strongly connected (every intersection reaches
//! every other, so no trip is ever stranded). An intersection may have any number of
//! outgoing links (issue #26 §1); the compass table the 4-way action encoding of the learned
//! policies reads exists only when each intersection has at most one outgoing link per compass
//! direction ([`Network::compass`]). A network may ban turns ([`BannedTurn`], see `turns`).

use super::ids::{Direction, IntersectionId, LinkId, RoadId};
use thiserror::Error;

/// An intersection with its position in metres (x east, y north) and external name.
#[derive(Clone, Debug, PartialEq)]
pub struct Intersection {
    pub name: String,
    pub x_m: f64,
    pub y_m: f64,
}

/// One direction of a road.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    pub from: IntersectionId,
    pub to: IntersectionId,
    pub length_m: f64,
    /// Free-flow time of the nominal vehicle (length / v_ff): Table I's ft.
    pub free_flow_s: f64,
    /// BPR capacity C_l (vehicles).
    pub capacity: f64,
    /// The compass direction nearest its heading (diagonals go to the nearer axis).
    pub direction: Direction,
    /// Its heading in degrees clockwise from north, `[0, 360)` (SUMO's convention).
    pub heading_deg: f64,
}

/// A road as the user described it. Roads' links are numbered in road order: a two-way road
/// owns two consecutive links (from → to, then to → from), a one-way road one (from → to), so
/// in a network of two-way roads road `r` owns links `2r` and `2r + 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct RoadSpec {
    pub name: String,
    pub a: IntersectionId,
    pub b: IntersectionId,
    pub length_m: f64,
    pub free_flow_s: f64,
    pub capacity: f64,
    /// Only `a → b` can be driven.
    pub oneway: bool,
}

/// Why a network description was rejected; every variant names the offending element.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum NetworkError {
    #[error("network has no intersections")]
    Empty,
    #[error("duplicate intersection id {0:?}")]
    DuplicateIntersection(String),
    #[error("duplicate road id {0:?}")]
    DuplicateRoad(String),
    #[error("road {road:?} refers to unknown intersection {intersection:?}")]
    UnknownIntersection { road: String, intersection: String },
    #[error("road {0:?} starts and ends at the same intersection")]
    SelfLoop(String),
    #[error("roads {0:?} and {1:?} both lead from {2:?} to {3:?}: the model holds one link per ordered pair of intersections")]
    ParallelRoads(String, String, String, String),
    #[error("road {road:?}: {field} must be positive and finite, got {value}")]
    NonPositive {
        road: String,
        field: &'static str,
        value: f64,
    },
    #[error("intersection {0:?} has a non-finite coordinate")]
    BadCoordinate(String),
    #[error("intersection {intersection:?} has two outgoing roads heading {direction:?} ({a:?}, {b:?}); the per-vehicle learned policies' 4-way action needs at most one per compass direction (a per-link policy acts on any junction)")]
    DirectionClash {
        intersection: String,
        direction: Direction,
        a: String,
        b: String,
    },
    #[error("network is not connected: intersection {0:?} cannot be reached from {1:?}")]
    Disconnected(String, String),
    #[error("network is not strongly connected: intersection {0:?} has no way back to {1:?} (one-way roads lead there and not back)")]
    NoWayBack(String, String),
    #[error("banned turn {turn}: {problem}")]
    UnknownTurn {
        /// `"FROM" → "VIA" → "TO"`, as the file names them.
        turn: String,
        problem: String,
    },
    #[error("every turn out of link {0} is banned: a vehicle arriving on it could not go on")]
    TurnDeadEnd(String),
    #[error(
        "with its banned turns, link {from} cannot reach link {to}: some vehicle would be stranded"
    )]
    TurnsStrand { from: String, to: String },
    #[error("grid needs at least 1x2 intersections and positive block sizes, got {rows}x{cols}")]
    BadGrid { rows: usize, cols: usize },
}

/// The outgoing link per intersection and compass direction (N, E, S, W), for the learned
/// policies' 4-way action; see [`Network::compass`].
pub type CompassTable = Vec<[Option<LinkId>; 4]>;

/// The immutable, validated road graph.
#[derive(Clone, Debug)]
pub struct Network {
    intersections: Vec<Intersection>,
    links: Vec<Link>,
    road_names: Vec<String>,
    /// Per link: its road.
    road_of: Vec<RoadId>,
    /// Road `r` owns links `road_first[r]..road_first[r + 1]`.
    road_first: Vec<u32>,
    /// `0..num_links` as ids, so [`Network::road_links`] can hand out slices.
    link_ids: Vec<LinkId>,
    /// The compass table, or why the network has none.
    compass: Result<CompassTable, NetworkError>,
    /// Outgoing links per intersection, by compass direction and then heading.
    out_list: Vec<Vec<LinkId>>,
    /// Incoming links per intersection, in link order.
    in_list: Vec<Vec<LinkId>>,
    /// Intersection ids by external name (the server resolves names on every report).
    by_name: std::collections::HashMap<String, IntersectionId>,
    /// The allowed turns, if some are banned ([`Network::with_banned_turns`]).
    turns: Option<turns::Turns>,
}

impl Network {
    /// Builds and validates a network from intersections and road specs.
    pub fn new(
        intersections: Vec<Intersection>,
        roads: Vec<RoadSpec>,
    ) -> Result<Self, NetworkError> {
        if intersections.is_empty() {
            return Err(NetworkError::Empty);
        }
        let mut seen = std::collections::HashSet::new();
        for i in &intersections {
            if !seen.insert(i.name.as_str()) {
                return Err(NetworkError::DuplicateIntersection(i.name.clone()));
            }
            if !i.x_m.is_finite() || !i.y_m.is_finite() {
                return Err(NetworkError::BadCoordinate(i.name.clone()));
            }
        }
        let mut road_seen = std::collections::HashSet::new();
        let mut pair_seen = std::collections::HashMap::new();
        let n = intersections.len();
        let mut links = Vec::with_capacity(roads.len() * 2);
        let mut road_of = Vec::with_capacity(roads.len() * 2);
        let mut road_first = Vec::with_capacity(roads.len() + 1);
        for (ri, r) in roads.iter().enumerate() {
            if !road_seen.insert(r.name.as_str()) {
                return Err(NetworkError::DuplicateRoad(r.name.clone()));
            }
            for (field, value) in [
                ("length_m", r.length_m),
                ("free_flow_s", r.free_flow_s),
                ("capacity", r.capacity),
            ] {
                if !(value.is_finite() && value > 0.0) {
                    return Err(NetworkError::NonPositive {
                        road: r.name.clone(),
                        field,
                        value,
                    });
                }
            }
            for end in [r.a, r.b] {
                if end.index() >= n {
                    return Err(NetworkError::UnknownIntersection {
                        road: r.name.clone(),
                        intersection: end.to_string(),
                    });
                }
            }
            if r.a == r.b {
                return Err(NetworkError::SelfLoop(r.name.clone()));
            }
            let dirs: &[(IntersectionId, IntersectionId)] = if r.oneway {
                &[(r.a, r.b)]
            } else {
                &[(r.a, r.b), (r.b, r.a)]
            };
            road_first.push(links.len() as u32);
            for &(from, to) in dirs {
                if let Some(prev) = pair_seen.insert((from, to), r.name.clone()) {
                    return Err(NetworkError::ParallelRoads(
                        prev,
                        r.name.clone(),
                        intersections[from.index()].name.clone(),
                        intersections[to.index()].name.clone(),
                    ));
                }
                let (f, t) = (&intersections[from.index()], &intersections[to.index()]);
                let (dx, dy) = (t.x_m - f.x_m, t.y_m - f.y_m);
                links.push(Link {
                    from,
                    to,
                    length_m: r.length_m,
                    free_flow_s: r.free_flow_s,
                    capacity: r.capacity,
                    direction: Direction::from_vector(dx, dy),
                    heading_deg: dx.atan2(dy).to_degrees().rem_euclid(360.0),
                });
                road_of.push(RoadId::from_index(ri));
            }
        }
        road_first.push(links.len() as u32);
        let mut out_list: Vec<Vec<LinkId>> = vec![Vec::new(); n];
        let mut in_list: Vec<Vec<LinkId>> = vec![Vec::new(); n];
        for (i, l) in links.iter().enumerate() {
            out_list[l.from.index()].push(LinkId::from_index(i));
            in_list[l.to.index()].push(LinkId::from_index(i));
        }
        for out in &mut out_list {
            out.sort_by(|&a, &b| {
                let (a, b) = (&links[a.index()], &links[b.index()]);
                a.direction
                    .index()
                    .cmp(&b.direction.index())
                    .then(a.heading_deg.total_cmp(&b.heading_deg))
            });
        }
        let compass = compass_table(&intersections, &links, &road_of, &roads, &out_list);
        let by_name = intersections
            .iter()
            .enumerate()
            .map(|(i, x)| (x.name.clone(), IntersectionId::from_index(i)))
            .collect();
        let net = Network {
            by_name,
            intersections,
            link_ids: (0..links.len()).map(LinkId::from_index).collect(),
            links,
            road_names: roads.into_iter().map(|r| r.name).collect(),
            road_of,
            road_first,
            compass,
            out_list,
            in_list,
            turns: None,
        };
        net.check_strongly_connected()?;
        Ok(net)
    }

    /// Every intersection reachable from the first, and the first from every intersection.
    fn check_strongly_connected(&self) -> Result<(), NetworkError> {
        let first = &self.intersections[0].name;
        if let Some(i) = self.unreached(true) {
            let name = self.intersections[i].name.clone();
            return Err(NetworkError::Disconnected(name, first.clone()));
        }
        if let Some(i) = self.unreached(false) {
            let name = self.intersections[i].name.clone();
            return Err(NetworkError::NoWayBack(name, first.clone()));
        }
        Ok(())
    }

    /// The first intersection not reached from intersection 0 along the links (`forward`) or
    /// against them.
    fn unreached(&self, forward: bool) -> Option<usize> {
        let mut reached = vec![false; self.intersections.len()];
        let mut stack = vec![IntersectionId(0)];
        reached[0] = true;
        while let Some(m) = stack.pop() {
            let next = if forward {
                self.outgoing(m)
            } else {
                self.incoming(m)
            };
            for &l in next {
                let link = &self.links[l.index()];
                let other = if forward { link.to } else { link.from };
                if !reached[other.index()] {
                    reached[other.index()] = true;
                    stack.push(other);
                }
            }
        }
        reached.iter().position(|r| !r)
    }

    pub fn intersections(&self) -> &[Intersection] {
        &self.intersections
    }
    pub fn intersection(&self, m: IntersectionId) -> &Intersection {
        &self.intersections[m.index()]
    }
    pub fn links(&self) -> &[Link] {
        &self.links
    }
    pub fn link(&self, l: LinkId) -> &Link {
        &self.links[l.index()]
    }
    pub fn num_intersections(&self) -> usize {
        self.intersections.len()
    }
    pub fn num_links(&self) -> usize {
        self.links.len()
    }
    pub fn num_roads(&self) -> usize {
        self.road_names.len()
    }
    pub fn road_name(&self, r: RoadId) -> &str {
        &self.road_names[r.index()]
    }
    /// The external name of a link, `"FROM->TO"` (the API's, the dashboard's, FCD's edge).
    pub fn link_name(&self, l: LinkId) -> String {
        let link = self.link(l);
        format!(
            "{}->{}",
            self.intersection(link.from).name,
            self.intersection(link.to).name
        )
    }
    /// Outgoing links of `m`: by compass direction (N, E, S, W), then by heading.
    #[inline]
    pub fn outgoing(&self, m: IntersectionId) -> &[LinkId] {
        &self.out_list[m.index()]
    }
    /// Incoming links of `m`, in link order.
    #[inline]
    pub fn incoming(&self, m: IntersectionId) -> &[LinkId] {
        &self.in_list[m.index()]
    }
    /// The road link `l` is one direction of.
    #[inline]
    pub fn road_of(&self, l: LinkId) -> RoadId {
        self.road_of[l.index()]
    }
    /// The other direction of `l`'s road; `None` for a one-way road.
    #[inline]
    pub fn reverse(&self, l: LinkId) -> Option<LinkId> {
        match *self.road_links(self.road_of(l)) {
            [a, b] => Some(if a == l { b } else { a }),
            _ => None,
        }
    }
    /// The links of road `r`: `[from → to]` for a one-way road, `[from → to, to → from]`.
    #[inline]
    pub fn road_links(&self, r: RoadId) -> &[LinkId] {
        let (a, b) = (self.road_first[r.index()], self.road_first[r.index() + 1]);
        &self.link_ids[a as usize..b as usize]
    }
    /// The compass table the learned policies' 4-way action reads, or — for a network with
    /// two outgoing links of one intersection in one compass direction — the clash, so a
    /// learned policy refuses the network naming it ([`NetworkError::DirectionClash`]).
    pub fn compass(&self) -> Result<&CompassTable, &NetworkError> {
        self.compass.as_ref()
    }
    /// The outgoing link of `m` heading `d`, if any. Always `None` on a network without a
    /// compass table ([`Network::compass`]): the learned policies that read it check the
    /// table exists when they are bound to a network.
    #[inline]
    pub fn outgoing_in(&self, m: IntersectionId, d: Direction) -> Option<LinkId> {
        match &self.compass {
            Ok(t) => t[m.index()][d.index()],
            Err(_) => None,
        }
    }
    /// The link from `a` to the adjacent `b`, if they are adjacent.
    pub fn link_between(&self, a: IntersectionId, b: IntersectionId) -> Option<LinkId> {
        self.outgoing(a)
            .iter()
            .copied()
            .find(|&l| self.links[l.index()].to == b)
    }
    /// Looks an intersection up by its external name.
    pub fn intersection_by_name(&self, name: &str) -> Option<IntersectionId> {
        self.by_name.get(name).copied()
    }
    /// Mean free-flow time over roads: the natural time scale of the reward.
    pub fn mean_free_flow_s(&self) -> f64 {
        self.links.iter().map(|l| l.free_flow_s).sum::<f64>() / self.links.len().max(1) as f64
    }
    /// Axis-aligned bounding box (min_x, min_y, max_x, max_y).
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        self.intersections.iter().fold(
            (
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, d), i| (a.min(i.x_m), b.min(i.y_m), c.max(i.x_m), d.max(i.y_m)),
        )
    }
}

/// The compass table, or the first intersection with two outgoing links in one compass
/// direction.
fn compass_table(
    intersections: &[Intersection],
    links: &[Link],
    road_of: &[RoadId],
    roads: &[RoadSpec],
    out_list: &[Vec<LinkId>],
) -> Result<CompassTable, NetworkError> {
    let mut table = vec![[None; 4]; out_list.len()];
    for (m, out) in out_list.iter().enumerate() {
        for &l in out {
            let d = links[l.index()].direction;
            let slot: &mut Option<LinkId> = &mut table[m][d.index()];
            if let Some(prev) = *slot {
                return Err(NetworkError::DirectionClash {
                    intersection: intersections[m].name.clone(),
                    direction: d,
                    a: roads[road_of[prev.index()].index()].name.clone(),
                    b: roads[road_of[l.index()].index()].name.clone(),
                });
            }
            *slot = Some(l);
        }
    }
    Ok(table)
}

mod grid;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod turn_tests;
mod turns;

pub use grid::GridSpec;
pub use turns::BannedTurn;
