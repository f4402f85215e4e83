//! The base router's route costs out of one decision intersection.
//!
//! Paper §III-A maps the actor's direction outputs to a next intersection among the adjacent
//! ones (§II-A); a residual decoding weighs each candidate by its analytic route cost (the
//! BPR/T̂ shortest path of §II-A, eq. 3, that the `travel-time` router minimises).
//! [`DirectionCosts`] is all a residual pick needs from the BS's picture of the roads, so it is
//! what the server carries from under its cell lock to the pick it makes off it. Pure.

use crate::model::routing::ToDest;
use crate::model::{Direction, IntersectionId, LinkId, Network};

/// What a residual pick at one intersection needs: per direction (N, E, S, W) the route cost
/// through it and the base router's cost-to-go from its end, and the cost-to-go from the
/// intersection itself (for the `RouteGuard`). Small and `Copy`, so it can leave the lock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionCosts {
    /// `link_cost[l] + rest`; infinite where there is no link (or the turn is banned).
    pub through: [f64; 4],
    /// The cost to go after `l` (`dist[to(l)]` without banned turns); infinite where there is
    /// no link (or the turn is banned).
    pub rest: [f64; 4],
    /// The cost to go from `at` for this CV (`dist[at]` without banned turns).
    pub here: f64,
}

impl DirectionCosts {
    /// The route costs out of `at` for a CV that came by `came`, on `link_cost` (the
    /// decoding's base costs), with `to` the `link_cost`-shortest costs to the destination.
    pub fn out_of(
        net: &Network,
        at: IntersectionId,
        came: Option<LinkId>,
        link_cost: &[f64],
        to: ToDest<'_>,
    ) -> DirectionCosts {
        let mut c = DirectionCosts {
            through: [f64::INFINITY; 4],
            rest: [f64::INFINITY; 4],
            here: to.from(net, at, came),
        };
        for d in Direction::ALL {
            if let Some(l) = net.outgoing_allowed(at, d, came) {
                c.rest[d.index()] = to.rest_after(net, l);
                c.through[d.index()] = link_cost[l.index()] + c.rest[d.index()];
            }
        }
        c
    }
}
