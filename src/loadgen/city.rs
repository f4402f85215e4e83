//! `agdrp loadgen --cells …`: one fleet driven across the cells of a city (docs/CLUSTER.md).
//!
//! Each vehicle attaches to the cell whose BS site is nearest its origin, and from then talks
//! to whichever cell serves it: when a cell hands it over, the last message of its grants
//! stream is a `Redirect`, and the vehicle calls `Resume` at the redirect's address with its
//! session id, its own session token and the one-time handover token, opens its grants stream
//! there and goes on (`driver::follow`). The fleet moves on cell 0's slot clock; every cell
//! runs slots of the same length, and a report carries the slot and RB of the grant it answers,
//! in the numbering of the cell that made it.

use crate::model::cells::CellPlan;
use crate::model::{IntersectionId, Network, Position};
use std::sync::Arc;

/// The cells a city fleet drives.
#[derive(Clone, Debug)]
pub struct City {
    /// The gRPC address of every cell, by cell id (`http://host:port`).
    pub targets: Vec<String>,
    /// The city's plan (the same as the cells'): where each vehicle attaches.
    pub plan: Arc<CellPlan>,
}

impl City {
    /// The cell a vehicle standing at `origin` attaches to: the nearest BS site (ties to the
    /// lower id).
    pub fn home_of(&self, net: &Network, origin: IntersectionId) -> usize {
        let m = net.intersection(origin);
        let d2 = |x: f64, y: f64| (x - m.x_m).powi(2) + (y - m.y_m).powi(2);
        let mut best = (0usize, f64::INFINITY);
        for (k, c) in self.plan.cells().iter().enumerate() {
            let d = d2(c.x_m, c.y_m);
            if d < best.1 {
                best = (k, d);
            }
        }
        best.0
    }

    /// Every cell, nearest BS site to `at` first (ties to the lower id): where a vehicle
    /// whose cell stopped answering looks for one that takes it (`driver::rehome`).
    pub fn by_distance(&self, net: &Network, at: Position) -> Vec<usize> {
        let (x, y) = crate::model::snap::xy(net, at);
        let d2 = |c: &crate::model::cells::CellSpec| (c.x_m - x).powi(2) + (c.y_m - y).powi(2);
        let cells = self.plan.cells();
        let mut order: Vec<usize> = (0..cells.len()).collect();
        order.sort_by(|&a, &b| d2(&cells[a]).total_cmp(&d2(&cells[b])).then(a.cmp(&b)));
        order
    }
}

/// A cell's address as a URL a client can dial: cells advertise `host:port` by default.
pub fn dialable(address: &str) -> String {
    if address.contains("://") {
        address.to_owned()
    } else {
        format!("http://{address}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_are_tried_nearest_site_first() {
        let sc = crate::cli::load_scenario("paper").unwrap();
        let net = sc.build_network().unwrap();
        let plan = CellPlan::grid(&net, 1, 2, sc.radio.rbs).unwrap();
        let city = City {
            targets: vec![String::new(); 2],
            plan: Arc::new(plan),
        };
        let west = net.intersection_by_name("r0c0").unwrap();
        let east = net.intersection_by_name("r3c3").unwrap();
        assert_eq!(city.by_distance(&net, Position::At(west)), vec![0, 1]);
        assert_eq!(city.by_distance(&net, Position::At(east)), vec![1, 0]);
    }

    #[test]
    fn an_advertised_host_and_port_is_dialled_over_plain_http() {
        assert_eq!(dialable("127.0.0.1:50051"), "http://127.0.0.1:50051");
        assert_eq!(dialable("https://cell-1:443"), "https://cell-1:443");
    }
}
