//! The road network: intersections joined by bidirectional roads, each two directed links.
//!
//! A [`Network`] is built once (from the 3GPP TR 36.885 Annex A grid builder or from a JSON file,
//! see [`super::network_json`]) and is immutable afterwards; it is validated on construction so
//! every other module can index it without checks: ids are dense, lengths are positive and
//! finite, the graph is connected, and each intersection has at most one outgoing link per
//! compass direction (the 4-way action encoding needs that).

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
    pub direction: Direction,
}

/// A road as the user described it; it owns links `2r` (from → to) and `2r + 1` (to → from).
#[derive(Clone, Debug, PartialEq)]
pub struct RoadSpec {
    pub name: String,
    pub a: IntersectionId,
    pub b: IntersectionId,
    pub length_m: f64,
    pub free_flow_s: f64,
    pub capacity: f64,
}

/// Why a network description was rejected; every variant names the offending element.
#[derive(Debug, Error, PartialEq)]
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
    #[error("roads {0:?} and {1:?} join the same two intersections")]
    ParallelRoads(String, String),
    #[error("road {road:?}: {field} must be positive and finite, got {value}")]
    NonPositive {
        road: String,
        field: &'static str,
        value: f64,
    },
    #[error("intersection {0:?} has a non-finite coordinate")]
    BadCoordinate(String),
    #[error("intersection {intersection:?} has two outgoing roads heading {direction:?} ({a:?}, {b:?}); the 4-way action needs at most one per compass direction")]
    DirectionClash {
        intersection: String,
        direction: Direction,
        a: String,
        b: String,
    },
    #[error("network is not connected: intersection {0:?} cannot be reached from {1:?}")]
    Disconnected(String, String),
    #[error("grid needs at least 1x2 intersections and positive block sizes, got {rows}x{cols}")]
    BadGrid { rows: usize, cols: usize },
}

/// The immutable, validated road graph.
#[derive(Clone, Debug)]
pub struct Network {
    intersections: Vec<Intersection>,
    links: Vec<Link>,
    road_names: Vec<String>,
    /// Outgoing link per intersection and direction.
    out: Vec<[Option<LinkId>; 4]>,
    /// Outgoing links per intersection (compact, direction order).
    out_list: Vec<Vec<LinkId>>,
    /// Intersection ids by external name (the server resolves names on every report).
    by_name: std::collections::HashMap<String, IntersectionId>,
}

/// Parameters of the 3GPP TR 36.885 Annex A urban grid.
#[derive(Clone, Copy, Debug)]
pub struct GridSpec {
    pub rows: usize,
    pub cols: usize,
    /// East–west block length (Annex A: 433 m).
    pub block_x_m: f64,
    /// North–south block length (Annex A: 250 m).
    pub block_y_m: f64,
    pub free_flow_mps: f64,
    pub capacity: f64,
}

impl Default for GridSpec {
    fn default() -> Self {
        GridSpec {
            rows: 4,
            cols: 4,
            block_x_m: 433.0,
            block_y_m: 250.0,
            free_flow_mps: 13.9,
            capacity: 4.0,
        }
    }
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
        for r in &roads {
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
            let key = (r.a.min(r.b), r.a.max(r.b));
            if let Some(prev) = pair_seen.insert(key, r.name.clone()) {
                return Err(NetworkError::ParallelRoads(prev, r.name.clone()));
            }
            for (from, to) in [(r.a, r.b), (r.b, r.a)] {
                let (f, t) = (&intersections[from.index()], &intersections[to.index()]);
                links.push(Link {
                    from,
                    to,
                    length_m: r.length_m,
                    free_flow_s: r.free_flow_s,
                    capacity: r.capacity,
                    direction: Direction::from_vector(t.x_m - f.x_m, t.y_m - f.y_m),
                });
            }
        }
        let mut out = vec![[None; 4]; n];
        for (i, l) in links.iter().enumerate() {
            let slot = &mut out[l.from.index()][l.direction.index()];
            if let Some(prev) = *slot {
                let prev: LinkId = prev;
                return Err(NetworkError::DirectionClash {
                    intersection: intersections[l.from.index()].name.clone(),
                    direction: l.direction,
                    a: roads[prev.road().index()].name.clone(),
                    b: roads[i / 2].name.clone(),
                });
            }
            *slot = Some(LinkId::from_index(i));
        }
        let out_list = out
            .iter()
            .map(|dirs| dirs.iter().flatten().copied().collect())
            .collect();
        let by_name = intersections
            .iter()
            .enumerate()
            .map(|(i, x)| (x.name.clone(), IntersectionId::from_index(i)))
            .collect();
        let net = Network {
            by_name,
            intersections,
            links,
            road_names: roads.into_iter().map(|r| r.name).collect(),
            out,
            out_list,
        };
        net.check_connected()?;
        Ok(net)
    }

    fn check_connected(&self) -> Result<(), NetworkError> {
        let mut reached = vec![false; self.intersections.len()];
        let mut stack = vec![IntersectionId(0)];
        reached[0] = true;
        while let Some(m) = stack.pop() {
            for &l in self.outgoing(m) {
                let to = self.links[l.index()].to;
                if !reached[to.index()] {
                    reached[to.index()] = true;
                    stack.push(to);
                }
            }
        }
        match reached.iter().position(|r| !r) {
            Some(i) => Err(NetworkError::Disconnected(
                self.intersections[i].name.clone(),
                self.intersections[0].name.clone(),
            )),
            None => Ok(()),
        }
    }

    /// The Annex A grid: `rows × cols` intersections, blocks `block_x_m × block_y_m`.
    /// Intersection `(r, c)` is named `"r{r}c{c}"` and sits at `(c·block_x, r·block_y)`.
    pub fn grid(spec: GridSpec) -> Result<Self, NetworkError> {
        let GridSpec {
            rows,
            cols,
            block_x_m,
            block_y_m,
            free_flow_mps,
            capacity,
        } = spec;
        if rows * cols < 2 || !(block_x_m > 0.0 && block_y_m > 0.0 && free_flow_mps > 0.0) {
            return Err(NetworkError::BadGrid { rows, cols });
        }
        let id = |r: usize, c: usize| IntersectionId::from_index(r * cols + c);
        let mut nodes = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                nodes.push(Intersection {
                    name: format!("r{r}c{c}"),
                    x_m: c as f64 * block_x_m,
                    y_m: r as f64 * block_y_m,
                });
            }
        }
        let mut roads = Vec::new();
        let mut road = |a: IntersectionId, b: IntersectionId, len: f64| {
            roads.push(RoadSpec {
                name: format!("{}-{}", nodes[a.index()].name, nodes[b.index()].name),
                a,
                b,
                length_m: len,
                free_flow_s: len / free_flow_mps,
                capacity,
            })
        };
        for r in 0..rows {
            for c in 0..cols {
                if c + 1 < cols {
                    road(id(r, c), id(r, c + 1), block_x_m);
                }
                if r + 1 < rows {
                    road(id(r, c), id(r + 1, c), block_y_m);
                }
            }
        }
        Network::new(nodes, roads)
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
    /// Outgoing links of `m`, in N, E, S, W order.
    #[inline]
    pub fn outgoing(&self, m: IntersectionId) -> &[LinkId] {
        &self.out_list[m.index()]
    }
    /// The outgoing link of `m` heading `d`, if any.
    #[inline]
    pub fn outgoing_in(&self, m: IntersectionId, d: Direction) -> Option<LinkId> {
        self.out[m.index()][d.index()]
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_grid_has_16_intersections_24_roads_and_48_links() {
        let net = Network::grid(GridSpec::default()).unwrap();
        assert_eq!(net.num_intersections(), 16);
        assert_eq!(net.num_roads(), 24);
        assert_eq!(net.num_links(), 48);
        let ft: Vec<f64> = net.links().iter().map(|l| l.free_flow_s.round()).collect();
        assert!(ft.iter().all(|&t| t == 18.0 || t == 31.0), "{ft:?}");
        assert_eq!(ft.iter().filter(|&&t| t == 31.0).count(), 24);
    }

    #[test]
    fn grid_links_point_the_right_way_and_reverse_pairs_match() {
        let net = Network::grid(GridSpec::default()).unwrap();
        let corner = IntersectionId(0);
        assert_eq!(net.outgoing(corner).len(), 2);
        let east = net.outgoing_in(corner, Direction::East).unwrap();
        assert_eq!(net.link(east).to, IntersectionId(1));
        let north = net.outgoing_in(corner, Direction::North).unwrap();
        assert_eq!(net.link(north).to, IntersectionId(4));
        for (i, l) in net.links().iter().enumerate() {
            let rev = net.link(LinkId::from_index(i).reverse());
            assert_eq!((l.from, l.to), (rev.to, rev.from));
        }
    }

    fn node(name: &str, x: f64, y: f64) -> Intersection {
        Intersection {
            name: name.into(),
            x_m: x,
            y_m: y,
        }
    }
    fn road(name: &str, a: u32, b: u32, len: f64) -> RoadSpec {
        RoadSpec {
            name: name.into(),
            a: IntersectionId(a),
            b: IntersectionId(b),
            length_m: len,
            free_flow_s: len / 13.9,
            capacity: 4.0,
        }
    }

    #[test]
    fn a_disconnected_network_names_the_unreachable_intersection() {
        let err = Network::new(
            vec![
                node("a", 0.0, 0.0),
                node("b", 1.0, 0.0),
                node("c", 5.0, 5.0),
            ],
            vec![road("ab", 0, 1, 100.0)],
        )
        .unwrap_err();
        assert_eq!(err, NetworkError::Disconnected("c".into(), "a".into()));
    }

    #[test]
    fn bad_roads_are_rejected_by_name() {
        let nodes = || vec![node("a", 0.0, 0.0), node("b", 1.0, 0.0)];
        let e = Network::new(nodes(), vec![road("ab", 0, 1, -3.0)]).unwrap_err();
        assert!(e.to_string().contains("\"ab\"") && e.to_string().contains("length_m"));
        let e = Network::new(nodes(), vec![road("ab", 0, 1, 1.0), road("ab", 1, 0, 1.0)]);
        assert_eq!(e.unwrap_err(), NetworkError::DuplicateRoad("ab".into()));
        let e = Network::new(nodes(), vec![road("aa", 0, 0, 1.0)]).unwrap_err();
        assert_eq!(e, NetworkError::SelfLoop("aa".into()));
        let e = Network::new(vec![node("a", 0.0, 0.0), node("a", 1.0, 0.0)], vec![]);
        assert_eq!(
            e.unwrap_err(),
            NetworkError::DuplicateIntersection("a".into())
        );
    }

    #[test]
    fn two_roads_in_one_compass_direction_are_a_clash() {
        let e = Network::new(
            vec![
                node("a", 0.0, 0.0),
                node("b", 10.0, 1.0),
                node("c", 10.0, -1.0),
            ],
            vec![road("ab", 0, 1, 10.0), road("ac", 0, 2, 10.0)],
        )
        .unwrap_err();
        assert!(matches!(e, NetworkError::DirectionClash { .. }), "{e}");
    }
}
