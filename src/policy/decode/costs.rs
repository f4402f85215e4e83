//! The base router's route costs out of one decision intersection.
//!
//! Paper §III-A maps the actor's direction outputs to a next intersection among the adjacent
//! ones (§II-A); a residual decoding weighs each candidate by its analytic route cost (the
//! BPR/T̂ shortest path of §II-A, eq. 3, that the `travel-time` router minimises).
//! [`DirectionCosts`] is all a residual pick needs from the BS's picture of the roads, so it is
//! what the server carries from under its cell lock to the pick it makes off it. Pure.

use crate::model::routing::ToDest;
use crate::model::{IntersectionId, LinkId, Network};

/// What a residual pick at one intersection needs: per slot (the decision's candidate
/// out-links, `policy::slots`) the route cost through it and the base router's cost-to-go
/// from its end, and the cost-to-go from the intersection itself (for the `RouteGuard`).
/// Small, so it can leave the server's cell lock.
#[derive(Clone, Debug, PartialEq)]
pub struct DirectionCosts {
    /// `link_cost[l] + rest`; infinite for an empty slot.
    pub through: Vec<f64>,
    /// The cost to go after `l` (`dist[to(l)]` without banned turns); infinite for an empty
    /// slot.
    pub rest: Vec<f64>,
    /// The cost to go from `at` for this CV (`dist[at]` without banned turns).
    pub here: f64,
}

impl DirectionCosts {
    /// The route costs of `slots` out of `at` for a CV that came by `came`, on `link_cost`
    /// (the decoding's base costs), with `to` the `link_cost`-shortest costs to the
    /// destination.
    pub fn out_of(
        net: &Network,
        at: IntersectionId,
        came: Option<LinkId>,
        slots: &[Option<LinkId>],
        link_cost: &[f64],
        to: ToDest<'_>,
    ) -> DirectionCosts {
        let mut c = DirectionCosts {
            through: vec![f64::INFINITY; slots.len()],
            rest: vec![f64::INFINITY; slots.len()],
            here: to.from(net, at, came),
        };
        for (k, l) in slots.iter().enumerate() {
            if let Some(l) = *l {
                c.rest[k] = to.rest_after(net, l);
                c.through[k] = link_cost[l.index()] + c.rest[k];
            }
        }
        c
    }
}
