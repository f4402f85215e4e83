//! A city split into cells: which base station serves which road.
//!
//! One `agdrp serve` plays one BS (the paper's single cell). A city is served by many: each
//! [`CellSpec`] names a BS site (metres, like the intersections), its RBs and optionally the
//! roads it serves; a road nobody lists goes to the nearest site (its midpoint's Euclidean
//! distance; ties to the lower id). A [`CellPlan`] is that split, checked once: every road has
//! exactly one owner, every cell owns at least one road, ids are dense `0..n` (so a Kubernetes
//! StatefulSet's pod ordinal can be the cell id). Both directions of a road share its owner.
//!
//! Pure: the server's multi-cell mode (`crate::server::cluster`) and the load generator read
//! it; no I/O here.

use super::ids::{LinkId, RoadId};
use super::network::Network;
use thiserror::Error;

/// One base station of a city: its site, its RBs, and (optionally) the roads it serves.
#[derive(Clone, Debug, PartialEq)]
pub struct CellSpec {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    /// The cell's RBs per slot (its own radio; the scenario's `rbs` is one cell's).
    pub rbs: usize,
    /// Roads by name; empty: the roads nearest to the site among the unlisted ones.
    pub roads: Vec<String>,
}

/// Why a cell split was rejected; each names the offending cell or road.
#[derive(Debug, Error, PartialEq)]
pub enum CellsError {
    #[error("a city needs at least one cell")]
    Empty,
    #[error("cell ids must be 0..{n} in order; found {found} at position {at}")]
    NotDense { n: usize, at: usize, found: u32 },
    #[error("cell {cell}: its site has a non-finite coordinate")]
    BadSite { cell: u32 },
    #[error("cell {cell}: rbs must be at least 1")]
    NoRbs { cell: u32 },
    #[error("cell {cell} lists road {road:?}, which the network lacks")]
    UnknownRoad { cell: u32, road: String },
    #[error("road {road:?} is listed by cells {first} and {second}")]
    RoadTwice {
        road: String,
        first: u32,
        second: u32,
    },
    #[error("cell {cell} serves no road (move its site or list its roads)")]
    NoRoads { cell: u32 },
    #[error("grid split needs at least 1x1 cells, got {rows}x{cols}")]
    BadGrid { rows: usize, cols: usize },
    #[error("{rbs} RBs cannot be split over {cells} cells (each needs at least 1)")]
    TooFewRbs { rbs: usize, cells: usize },
}

/// A checked split of a network into cells.
#[derive(Clone, Debug, PartialEq)]
pub struct CellPlan {
    cells: Vec<CellSpec>,
    /// The owner of each road, by road index.
    owner: Vec<u32>,
    /// The owner of each link (its road's), by link index.
    link_owner: Vec<u32>,
}

impl CellPlan {
    /// Checks `cells` against `network` and assigns every unlisted road to its nearest site.
    pub fn new(network: &Network, cells: Vec<CellSpec>) -> Result<Self, CellsError> {
        if cells.is_empty() {
            return Err(CellsError::Empty);
        }
        for (at, c) in cells.iter().enumerate() {
            if c.id as usize != at {
                return Err(CellsError::NotDense {
                    n: cells.len(),
                    at,
                    found: c.id,
                });
            }
            if !(c.x_m.is_finite() && c.y_m.is_finite()) {
                return Err(CellsError::BadSite { cell: c.id });
            }
            if c.rbs == 0 {
                return Err(CellsError::NoRbs { cell: c.id });
            }
        }
        let roads = network.num_roads();
        let mut owner: Vec<Option<u32>> = vec![None; roads];
        for c in &cells {
            for name in &c.roads {
                let r = (0..roads)
                    .find(|&r| network.road_name(RoadId::from_index(r)) == name)
                    .ok_or_else(|| CellsError::UnknownRoad {
                        cell: c.id,
                        road: name.clone(),
                    })?;
                if let Some(first) = owner[r] {
                    return Err(CellsError::RoadTwice {
                        road: name.clone(),
                        first,
                        second: c.id,
                    });
                }
                owner[r] = Some(c.id);
            }
        }
        // Unlisted roads: the nearest site among the cells that list none.
        let open: Vec<&CellSpec> = cells.iter().filter(|c| c.roads.is_empty()).collect();
        let mut done = Vec::with_capacity(roads);
        for (r, o) in owner.into_iter().enumerate() {
            let id = match (o, open.is_empty()) {
                (Some(id), _) => id,
                (None, true) => nearest(network, r, &cells),
                (None, false) => nearest(network, r, &open),
            };
            done.push(id);
        }
        for c in &cells {
            if !done.contains(&c.id) {
                return Err(CellsError::NoRoads { cell: c.id });
            }
        }
        let link_owner = (0..network.num_links())
            .map(|l| done[network.road_of(LinkId::from_index(l)).index()])
            .collect();
        Ok(CellPlan {
            cells,
            owner: done,
            link_owner,
        })
    }

    /// `rows × cols` cells with their sites at the centres of equal tiles of the network's
    /// bounding box, the `rbs` split evenly (the first cells take the remainder).
    pub fn grid(
        network: &Network,
        rows: usize,
        cols: usize,
        rbs: usize,
    ) -> Result<Self, CellsError> {
        if rows == 0 || cols == 0 {
            return Err(CellsError::BadGrid { rows, cols });
        }
        let n = rows * cols;
        if rbs < n {
            return Err(CellsError::TooFewRbs { rbs, cells: n });
        }
        let (x0, y0, x1, y1) = network.bounds();
        let (w, h) = ((x1 - x0) / cols as f64, (y1 - y0) / rows as f64);
        let cells = (0..n)
            .map(|i| CellSpec {
                id: i as u32,
                x_m: x0 + w * ((i % cols) as f64 + 0.5),
                y_m: y0 + h * ((i / cols) as f64 + 0.5),
                rbs: rbs / n + usize::from(i < rbs % n),
                roads: Vec::new(),
            })
            .collect();
        CellPlan::new(network, cells)
    }

    pub fn cells(&self) -> &[CellSpec] {
        &self.cells
    }
    pub fn len(&self) -> usize {
        self.cells.len()
    }
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
    /// The cell `id`, if the plan has it.
    pub fn cell(&self, id: u32) -> Option<&CellSpec> {
        self.cells.get(id as usize)
    }
    /// The cell that serves road `r`.
    pub fn owner_of_road(&self, r: RoadId) -> u32 {
        self.owner[r.index()]
    }
    /// The cell that serves link `l` (its road's).
    pub fn owner(&self, l: LinkId) -> u32 {
        self.link_owner[l.index()]
    }
    /// The links (both directions of each road) cell `id` serves, in link order.
    pub fn links_of(&self, id: u32) -> Vec<LinkId> {
        (0..self.link_owner.len())
            .map(LinkId::from_index)
            .filter(|l| self.owner(*l) == id)
            .collect()
    }
    /// How many roads each cell serves, by cell id.
    pub fn road_counts(&self) -> Vec<usize> {
        let mut n = vec![0; self.cells.len()];
        for &o in &self.owner {
            n[o as usize] += 1;
        }
        n
    }
}

/// The id of the cell in `among` whose site is nearest road `r`'s midpoint.
fn nearest(network: &Network, r: usize, among: &[impl std::borrow::Borrow<CellSpec>]) -> u32 {
    let link = network.link(network.road_links(RoadId::from_index(r))[0]);
    let (a, b) = (
        network.intersection(link.from),
        network.intersection(link.to),
    );
    let (mx, my) = ((a.x_m + b.x_m) / 2.0, (a.y_m + b.y_m) / 2.0);
    let mut best = (f64::INFINITY, u32::MAX);
    for c in among {
        let c = c.borrow();
        let d = (c.x_m - mx).powi(2) + (c.y_m - my).powi(2);
        if d < best.0 || (d == best.0 && c.id < best.1) {
            best = (d, c.id);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::GridSpec;

    fn city() -> Network {
        Network::grid(GridSpec {
            rows: 20,
            cols: 20,
            ..GridSpec::default()
        })
        .unwrap()
    }

    #[test]
    fn a_two_by_two_split_gives_every_road_one_owner_and_balances_the_quarters() {
        let net = city();
        let plan = CellPlan::grid(&net, 2, 2, 2500).unwrap();
        assert_eq!(plan.len(), 4);
        let counts = plan.road_counts();
        assert_eq!(counts.iter().sum::<usize>(), net.num_roads());
        let (lo, hi) = (counts.iter().min().unwrap(), counts.iter().max().unwrap());
        assert!(hi - lo <= 20, "quarters are near-equal: {counts:?}");
        assert_eq!(plan.cells().iter().map(|c| c.rbs).sum::<usize>(), 2500);
        for l in 0..net.num_links() {
            let l = LinkId::from_index(l);
            assert_eq!(plan.owner(l), plan.owner(net.reverse(l).unwrap()));
        }
    }

    #[test]
    fn a_sixteen_cell_split_leaves_no_cell_without_roads() {
        let plan = CellPlan::grid(&city(), 4, 4, 2500).unwrap();
        assert!(plan.road_counts().iter().all(|&n| n > 0));
        let links: usize = (0..16).map(|c| plan.links_of(c).len()).sum();
        assert_eq!(links, city().num_links());
    }

    #[test]
    fn listed_roads_go_to_their_cell_and_the_rest_to_the_nearest_unlisted_site() {
        let net = city();
        let name = net.road_name(RoadId(0)).to_string();
        let (x0, y0, x1, y1) = net.bounds();
        let cells = vec![
            CellSpec {
                id: 0,
                x_m: x1,
                y_m: y1,
                rbs: 5,
                roads: vec![name],
            },
            CellSpec {
                id: 1,
                x_m: x0,
                y_m: y0,
                rbs: 5,
                roads: vec![],
            },
        ];
        let plan = CellPlan::new(&net, cells).unwrap();
        assert_eq!(plan.owner_of_road(RoadId(0)), 0);
        assert_eq!(plan.road_counts(), vec![1, net.num_roads() - 1]);
    }

    #[test]
    fn a_bad_split_is_refused_naming_the_cell_or_road() {
        let net = city();
        let c = |id, roads: Vec<&str>| CellSpec {
            id,
            x_m: 0.0,
            y_m: 0.0,
            rbs: 1,
            roads: roads.into_iter().map(String::from).collect(),
        };
        assert_eq!(CellPlan::new(&net, vec![]), Err(CellsError::Empty));
        assert!(matches!(
            CellPlan::new(&net, vec![c(1, vec![])]),
            Err(CellsError::NotDense { found: 1, .. })
        ));
        assert!(matches!(
            CellPlan::new(&net, vec![c(0, vec!["nope"])]),
            Err(CellsError::UnknownRoad { cell: 0, .. })
        ));
        let r = net.road_name(RoadId(3)).to_string();
        assert!(matches!(
            CellPlan::new(&net, vec![c(0, vec![&r]), c(1, vec![&r])]),
            Err(CellsError::RoadTwice {
                first: 0,
                second: 1,
                ..
            })
        ));
        // Two sites in one place: the second (higher id) never wins a tie.
        assert_eq!(
            CellPlan::new(&net, vec![c(0, vec![]), c(1, vec![])]),
            Err(CellsError::NoRoads { cell: 1 })
        );
        assert_eq!(
            CellPlan::grid(&net, 4, 4, 10),
            Err(CellsError::TooFewRbs { rbs: 10, cells: 16 })
        );
        let mut bad = c(0, vec![]);
        bad.x_m = f64::NAN;
        assert_eq!(
            CellPlan::new(&net, vec![bad]),
            Err(CellsError::BadSite { cell: 0 })
        );
    }
}
