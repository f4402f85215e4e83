//! The `per-link` encoding: a CV's own state and one feature block per candidate out-link of
//! its decision point, in the slots of a [`SlotLayout`] (issue #26 §1).
//!
//! The features are the `per-vehicle` encoding's (paper §III-A's state, per CV): the same six
//! own-state features and, per candidate, the same six link features — only the candidates
//! differ: the decision's slots instead of the four compass directions, and a banned turn is
//! an empty slot rather than a link. On a network with a compass table and no banned turns
//! the rows are exactly the `per-vehicle` ones (tested), so a policy trained on a grid sees
//! there what it saw in training. The actor reads them with one head shared by every slot
//! (`agent::torch::nets`), which is what lets one policy file act on any network.

use super::{Encoder, PER_VEHICLE_OWN, PER_VEHICLE_PER_DIR};
use crate::model::{IntersectionId, LinkId, VehicleId};
use crate::policy::slots::SlotLayout;
use crate::policy::Observation;

/// Inputs of the shared link head (and of the RB head): own state, then one link's block.
pub const PER_LINK_HEAD_IN: usize = PER_VEHICLE_OWN + PER_VEHICLE_PER_DIR;

/// A `per-link` row's length under a layout of `width` slots.
pub fn per_link_obs_dim(width: usize) -> usize {
    PER_VEHICLE_OWN + width * PER_VEHICLE_PER_DIR
}

/// A `per-link` row's output: one score per slot, then the RB output.
pub fn per_link_act_dim(width: usize) -> usize {
    width + 1
}

impl Encoder {
    /// Writes the `per-link` features of `v` into `out` (length
    /// [`per_link_obs_dim`]`(layout.width())`) and its decision point's slots into `slots`.
    /// `waiting_at` as in [`Encoder::per_vehicle`]; call [`Encoder::refresh`] first.
    pub fn per_link(
        &self,
        obs: &Observation<'_>,
        v: VehicleId,
        waiting_at: Option<IntersectionId>,
        layout: SlotLayout,
        slots: &mut Vec<Option<LinkId>>,
        out: &mut [f32],
    ) {
        assert_eq!(
            out.len(),
            per_link_obs_dim(layout.width()),
            "per-link feature buffer"
        );
        let (point, came) = self.own(obs, v, waiting_at, &mut out[..PER_VEHICLE_OWN]);
        layout.fill(obs.network, point, came, slots);
        let dest = obs.bs.vehicle(v).destination;
        for (k, &l) in slots.iter().enumerate() {
            let base = PER_VEHICLE_OWN + k * PER_VEHICLE_PER_DIR;
            self.link_slot(obs, l, dest, &mut out[base..base + PER_VEHICLE_PER_DIR]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::decode::test_grid::env;
    use crate::policy::encoding::{active_rows, PER_VEHICLE_OBS_DIM};
    use crate::sim::RewardScales;

    #[test]
    fn on_a_grid_the_per_link_rows_are_the_per_vehicle_rows() {
        let mut e = env();
        let net = e.network().clone();
        let scales = RewardScales {
            time_s: net.mean_free_flow_s(),
            aoi_slots: 4.0,
        };
        let mut enc = Encoder::new(&net, scales);
        let mut p = crate::policy::analytic(
            "travel-time",
            "round-robin",
            &net,
            crate::policy::RouterParams::default(),
            1,
        )
        .unwrap();
        let mut a = crate::policy::Action::default();
        let layout = SlotLayout::for_network(&net);
        assert_eq!(per_link_obs_dim(layout.width()), PER_VEHICLE_OBS_DIM);
        let mut slots = Vec::new();
        let mut checked = 0;
        for _ in 0..200 {
            use crate::policy::Policy;
            let obs = e.observation();
            enc.refresh(&obs);
            let (rows, waiting) = active_rows(&obs);
            for (v, w) in rows.iter().zip(&waiting) {
                let mut pv = [0f32; PER_VEHICLE_OBS_DIM];
                let mut pl = [0f32; PER_VEHICLE_OBS_DIM];
                enc.per_vehicle(&obs, *v, *w, &mut pv);
                enc.per_link(&obs, *v, *w, layout, &mut slots, &mut pl);
                assert_eq!(pv, pl);
                checked += 1;
            }
            p.act_into(&obs, &mut a).unwrap();
            e.step(&a).unwrap();
        }
        assert!(checked > 1000, "{checked}");
    }
}
