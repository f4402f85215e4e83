//! The 3GPP TR 36.885 Annex A urban grid (the paper's network): a [`GridSpec`] and
//! [`Network::grid`], two-way roads between neighbouring intersections.

use super::{Intersection, Network, NetworkError, RoadSpec};
use crate::model::ids::IntersectionId;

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
                oneway: false,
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
}
