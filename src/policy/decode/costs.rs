//! The base router's route costs out of one decision intersection.
//!
//! Paper §III-A maps the actor's direction outputs to a next intersection among the adjacent
//! ones (§II-A); a residual decoding weighs each candidate by its analytic route cost (the
//! BPR/T̂ shortest path of §II-A, eq. 3, that the `travel-time` router minimises).
//! [`DirectionCosts`] is all a residual pick needs from the BS's picture of the roads, so it is
//! what the server carries from under its cell lock to the pick it makes off it. Pure.

use crate::model::{Direction, IntersectionId, Network};

/// What a residual pick at one intersection needs: per direction (N, E, S, W) the route cost
/// through it and the base router's cost-to-go from its end, and the cost-to-go from the
/// intersection itself (for the `RouteGuard`). Small and `Copy`, so it can leave the lock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionCosts {
    /// `link_cost[l] + dist[to(l)]`; infinite where there is no link.
    pub through: [f64; 4],
    /// `dist[to(l)]`; infinite where there is no link.
    pub rest: [f64; 4],
    /// `dist[at]`.
    pub here: f64,
}

impl DirectionCosts {
    /// The route costs out of `at` on `link_cost` (the decoding's base costs), with `dist` the
    /// `link_cost`-shortest cost from every intersection to the destination.
    pub fn out_of(
        net: &Network,
        at: IntersectionId,
        link_cost: &[f64],
        dist: &[f64],
    ) -> DirectionCosts {
        let mut c = DirectionCosts {
            through: [f64::INFINITY; 4],
            rest: [f64::INFINITY; 4],
            here: dist[at.index()],
        };
        for d in Direction::ALL {
            if let Some(l) = net.outgoing_in(at, d) {
                c.rest[d.index()] = dist[net.link(l).to.index()];
                c.through[d.index()] = link_cost[l.index()] + c.rest[d.index()];
            }
        }
        c
    }
}
