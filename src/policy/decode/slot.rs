//! The one next-hop decoding path of a learned policy, in two steps: prepare, then pick.
//!
//! Paper §III-A: the actor's direction outputs become the next intersection. DESIGN.md §2
//! promises one decision interface for the simulator and the server; for a learned policy that
//! means one decoding, and both call this one. The server needs it split: what reads the BS's
//! picture of the roads runs under its cell mutex, the actor runs off it (batched, possibly on
//! a GPU), and the pick after the actor answered must not take the lock again. So:
//!
//! 1. [`SlotDecoder::begin_slot`] once per slot on the slot's link estimates;
//! 2. [`SlotDecoder::prepare`] per decision, under the lock: a small owned
//!    [`PreparedDecision`] (the base router's costs for a residual decoding, nothing for the
//!    paper's argmax);
//! 3. [`PreparedDecision::pick`] with the actor's four scores, off the lock.
//!
//! The simulator (`decode_per_vehicle`) makes the same three calls back to back. Pure.

use super::costs::DirectionCosts;
use super::guard::RouteGuard;
use super::residual::{residual_pick, ResidualBase};
use super::route::{argmax_slots, RouteDecoding};
use crate::model::{IntersectionId, LinkEstimate, LinkId, Network};
use crate::policy::slots::SlotLayout;

/// The per-slot state of next-hop decoding, kept by its owner (a `PerVehicleDecoding` in the
/// simulator, the cell in the server) and begun afresh every slot.
///
/// Plain `residual` routes on `max(T̂, 0)`, the same costs as the rest-of-route estimate a
/// server answers with each hop ([`SlotDecoder::travel_time_to_go`]), so both share one
/// Dijkstra per destination and slot. Another base (`residual-aoi-aware:λ`) is begun on its
/// first use in a slot, and again when the decoding asked for changes (a server can swap its
/// policy while it runs).
#[derive(Clone, Debug, Default)]
pub struct SlotDecoder {
    /// The slot's estimates and slot length, for a base begun lazily.
    estimates: Vec<LinkEstimate>,
    slot_s: f64,
    /// `residual`'s base: T̂, begun with every slot.
    travel_time: ResidualBase,
    /// The last other residual base asked for, and whether it was begun this slot.
    other: ResidualBase,
    other_fresh: bool,
}

impl SlotDecoder {
    /// Starts a slot: `estimates` are the BS's link estimates the slot's encoding used (a
    /// decoding must route on the picture the actor saw), `slot_s` the slot length (the
    /// `aoi-aware` cost's AoI is in slots). Forgets every cost of the slot before.
    pub fn begin_slot(&mut self, net: &Network, estimates: &[LinkEstimate], slot_s: f64) {
        self.estimates.clear();
        self.estimates.extend_from_slice(estimates);
        self.slot_s = slot_s;
        self.travel_time
            .begin(RouteDecoding::Residual, net, estimates, slot_s);
        self.other_fresh = false;
    }

    /// Everything `route`'s pick for a CV at `at` (arrived by `came`) bound for `dest` needs
    /// from this slot's estimates (under the server's lock). Needs
    /// [`SlotDecoder::begin_slot`] for a residual decoding; the paper's argmax needs nothing.
    pub fn prepare(
        &mut self,
        net: &Network,
        route: RouteDecoding,
        at: IntersectionId,
        came: Option<LinkId>,
        dest: IntersectionId,
        layout: SlotLayout,
    ) -> PreparedDecision {
        let slots = layout.slots(net, at, came);
        let costs = match route {
            RouteDecoding::Argmax => None,
            RouteDecoding::Residual => Some(
                self.travel_time
                    .direction_costs(net, at, came, &slots, dest),
            ),
            RouteDecoding::ResidualAoiAware(_) => {
                if !self.other_fresh || self.other.kind() != route {
                    self.other.begin(route, net, &self.estimates, self.slot_s);
                    self.other_fresh = true;
                }
                Some(self.other.direction_costs(net, at, came, &slots, dest))
            }
        };
        PreparedDecision {
            at,
            came,
            slots,
            costs,
        }
    }

    /// The T̂ shortest-path time from `from` (arrived at by `came`, whose turns then bind) to
    /// `dest` on this slot's estimates (negative T̂ counting as 0): the rest-of-route estimate
    /// a server answers with a hop, sharing its Dijkstra with plain `residual`. Needs
    /// [`SlotDecoder::begin_slot`].
    pub fn travel_time_to_go(
        &mut self,
        net: &Network,
        from: IntersectionId,
        came: Option<LinkId>,
        dest: IntersectionId,
    ) -> f64 {
        self.travel_time.cost_after(net, from, came, dest)
    }
}

/// One next-hop decision, prepared: owned, small and free of BS state, so it can wait for the
/// actor off the server's lock.
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedDecision {
    /// The intersection the CV decides at.
    pub at: IntersectionId,
    /// The link it arrived by (its turns); `None` at its origin.
    pub came: Option<LinkId>,
    /// Its candidate out-links, one per score (`policy::slots`; empty slots are `None`).
    pub slots: Vec<Option<LinkId>>,
    /// The residual decoding's base-router costs out of `at`; `None` under the paper's argmax.
    pub costs: Option<DirectionCosts>,
}

impl PreparedDecision {
    /// The next intersection for the scores of its slots (`scores[k]` for `slots[k]`; N, E,
    /// S, W under the compass layout): the residual pick admitted by `guard`
    /// (`decode::residual`), or the masked argmax when there are no costs (the guard means
    /// nothing there). NaN scores rank lowest; ties go to the earlier slot. `None` only if
    /// every slot is empty.
    pub fn pick(&self, net: &Network, scores: &[f32], guard: RouteGuard) -> Option<IntersectionId> {
        match &self.costs {
            Some(c) => residual_pick(net, &self.slots, c, scores, guard),
            None => argmax_slots(net, &self.slots, scores),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_grid::{estimates, grid};
    use super::*;
    use crate::policy::decode::{masked_argmax, AoiPenalty};

    #[test]
    fn argmax_is_the_papers_masked_argmax() {
        let net = grid();
        let at = IntersectionId::from_index(12);
        let s = [0.1, 0.9, -0.2, 0.3];
        let p = SlotDecoder::default().prepare(
            &net,
            RouteDecoding::Argmax,
            at,
            None,
            IntersectionId::from_index(0),
            SlotLayout::Compass,
        );
        assert_eq!(p.costs, None);
        assert_eq!(
            p.pick(&net, &s, RouteGuard::Downhill),
            masked_argmax(&net, at, None, &s)
        );
    }

    #[test]
    fn the_other_base_is_begun_again_for_a_new_slot_or_a_new_penalty() {
        let net = grid();
        let (at, dest) = (
            IntersectionId::from_index(12),
            IntersectionId::from_index(14),
        );
        let mut est = estimates(&net, &vec![10.0; net.num_links()]);
        let east = net
            .outgoing_in(at, crate::model::Direction::East)
            .expect("east");
        let aoi = |l| RouteDecoding::ResidualAoiAware(AoiPenalty::new(l).unwrap());
        let mut dec = SlotDecoder::default();
        dec.begin_slot(&net, &est, 0.1);
        let plain = dec.prepare(&net, aoi(2.0), at, None, dest, SlotLayout::Compass);
        est[east.index()].aoi_sum_slots = 500.0;
        dec.begin_slot(&net, &est, 0.1);
        let stale = dec.prepare(&net, aoi(2.0), at, None, dest, SlotLayout::Compass);
        assert!(stale.costs.as_ref().unwrap().through[1] > plain.costs.unwrap().through[1]);
        let dearer = dec.prepare(&net, aoi(4.0), at, None, dest, SlotLayout::Compass);
        assert!(dearer.costs.unwrap().through[1] > stale.costs.unwrap().through[1]);
        // The T̂ base is untouched by either.
        let tt = dec.prepare(
            &net,
            RouteDecoding::Residual,
            at,
            None,
            dest,
            SlotLayout::Compass,
        );
        assert_eq!(tt.costs.unwrap().through[1], 20.0);
        assert_eq!(dec.travel_time_to_go(&net, at, None, dest), 20.0);
    }
}
