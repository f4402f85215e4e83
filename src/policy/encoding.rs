//! Observation encodings for learned policies (DESIGN.md §2; paper §III-A, the state).
//!
//! - **per-vehicle** (scales to any fleet; grids, networks with a compass table): one actor
//!   shared by all CVs. Each CV's input ([`PER_VEHICLE_OBS_DIM`] = 30 floats) is its own state
//!   and the BS's estimates of the up-to-four candidate links out of the intersection where it
//!   decides next; its output
//!   ([`PER_VEHICLE_ACT_DIM`] = 5) is 4 direction scores (N, E, S, W) and one RB priority.
//! - **per-link** (any junction; `per_link`): the same features with one block per candidate
//!   out-link of the decision's slots (`policy::slots`) instead of per compass direction, read by
//!   an actor with one head shared by every slot, so one policy file acts on any network.
//! - **central** (the paper's): one vector for the whole cell — per CV its reported position,
//!   destination, selected next intersection, AoI and arrival flag; per link its AoI, Ĉ and T̂
//!   — for a fixed V and network; the output has 4 direction scores and N RB scores per CV.
//!
//! Paper §III-A gives the central state; decoding the actor's outputs is `policy::decode`.
//! Every feature is normalised by the scenario's reward scales (`Scenario::reward_scales`:
//! time — mean free-flow time — and AoI — V/N), so one encoding serves every scenario. The
//! exact layout is a contract with trained files: `docs/POLICY_FORMAT.md`.

use super::{Decision, Observation};
use crate::model::routing::free_flow_table;
use crate::model::{Direction, IntersectionId, LinkEstimate, LinkId, Network, Position, VehicleId};
use crate::sim::RewardScales;

/// Own-state features of the per-vehicle encoding.
pub const PER_VEHICLE_OWN: usize = 6;
/// Features per candidate direction.
pub const PER_VEHICLE_PER_DIR: usize = 6;
/// Input size of the per-vehicle actor.
pub const PER_VEHICLE_OBS_DIM: usize = PER_VEHICLE_OWN + 4 * PER_VEHICLE_PER_DIR;
/// Output size of the per-vehicle actor: N, E, S, W scores and the RB priority.
pub const PER_VEHICLE_ACT_DIM: usize = 5;
/// Features per CV in the central encoding.
pub const CENTRAL_PER_CV: usize = 8;
/// Features per link in the central encoding.
pub const CENTRAL_PER_LINK: usize = 3;
/// Every feature is clipped to ±this. T̂ is unbounded (F̂/Ĉ can be large when stale CVs pile
/// up on a link and the noise drives Ĉ to its floor), and the replay buffer stores features as
/// f16, which overflows to infinity past 65504 and then poisons training with NaN.
pub const FEATURE_CLIP: f32 = 1000.0;

#[inline]
pub(crate) fn feature(x: f64) -> f32 {
    (x as f32).clamp(-FEATURE_CLIP, FEATURE_CLIP)
}

/// Static data the encodings need, built once per network and scenario.
#[derive(Clone, Debug)]
pub struct Encoder {
    ff_to: Vec<f64>,
    m: usize,
    time_scale_s: f64,
    aoi_scale_slots: f64,
    bounds: (f64, f64, f64, f64),
    estimates: Vec<LinkEstimate>,
}

impl Encoder {
    /// `scales`: the reward's normalisers (`Scenario::reward_scales`), so features and reward
    /// are in the same units.
    pub fn new(network: &Network, scales: RewardScales) -> Self {
        Encoder {
            ff_to: free_flow_table(network),
            m: network.num_intersections(),
            time_scale_s: scales.time_s,
            aoi_scale_slots: scales.aoi_slots,
            bounds: network.bounds(),
            estimates: Vec::new(),
        }
    }

    fn ff(&self, from: IntersectionId, dest: IntersectionId) -> f64 {
        self.ff_to[dest.index() * self.m + from.index()]
    }

    /// Refreshes the BS link estimates for this slot; call once before encoding CVs.
    pub fn refresh(&mut self, obs: &Observation<'_>) {
        obs.bs.estimate_all(obs.network, &mut self.estimates);
    }

    /// [`Encoder::refresh`] from estimates already computed for this slot (the server
    /// computes them once per slot for every use).
    pub fn refresh_from(&mut self, estimates: &[LinkEstimate]) {
        self.estimates.clear();
        self.estimates.extend_from_slice(estimates);
    }

    /// Where `v` decides next, the free-flow time until it gets there, and the link that time
    /// is on (`None` when it is 0). A waiting CV decides where it stands. Otherwise the BS
    /// dead-reckons from what it knows — the last report and the last next hop it gave:
    /// reported at `m` and told to go to `n` ⇒ on `m→n`; reported on `a→b` and told `c ≠ b`
    /// (given at `b`) ⇒ past `b`, on `b→c`; else on the reported link, `(1 − offset/length)·ft`
    /// from its end. Without this a next hop would change the features only at the CV's next
    /// report, long after the decision that caused it.
    pub(crate) fn decision_point(
        obs: &Observation<'_>,
        v: VehicleId,
        waiting_at: Option<IntersectionId>,
    ) -> (IntersectionId, f64, Option<LinkId>) {
        if let Some(at) = waiting_at {
            return (at, 0.0, None);
        }
        let net = obs.network;
        let veh = obs.bs.vehicle(v);
        let full = |from: IntersectionId, to: IntersectionId| {
            net.link_between(from, to)
                .map(|l| (to, net.link(l).free_flow_s, Some(l)))
        };
        match veh.reported {
            Position::At(m) => veh
                .next_hop
                .and_then(|n| full(m, n))
                .unwrap_or((m, 0.0, None)),
            Position::On { link, offset_m } => {
                let l = net.link(link);
                match veh.next_hop {
                    Some(c) if c != l.to => full(l.to, c).unwrap_or((l.to, 0.0, None)),
                    _ => (
                        l.to,
                        (1.0 - offset_m / l.length_m).clamp(0.0, 1.0) * l.free_flow_s,
                        Some(link),
                    ),
                }
            }
        }
    }

    /// The BS link estimates of the slot (after [`Encoder::refresh`]).
    pub fn estimates(&self) -> &[LinkEstimate] {
        &self.estimates
    }

    /// Writes the per-vehicle features of `v` into `out` (length [`PER_VEHICLE_OBS_DIM`]).
    /// `waiting_at` is the intersection where `v` waits for a next hop now, if it does.
    /// Call [`Encoder::refresh`] for the slot first.
    pub fn per_vehicle(
        &self,
        obs: &Observation<'_>,
        v: VehicleId,
        waiting_at: Option<IntersectionId>,
        out: &mut [f32],
    ) {
        assert_eq!(out.len(), PER_VEHICLE_OBS_DIM, "per-vehicle feature buffer");
        let (point, _) = self.own(obs, v, waiting_at, &mut out[..PER_VEHICLE_OWN]);
        let dest = obs.bs.vehicle(v).destination;
        for d in Direction::ALL {
            let base = PER_VEHICLE_OWN + d.index() * PER_VEHICLE_PER_DIR;
            let slot = &mut out[base..base + PER_VEHICLE_PER_DIR];
            self.link_slot(obs, obs.network.outgoing_in(point, d), dest, slot);
        }
    }

    /// The six own-state features of `v` into `out`; returns its decision point and the link
    /// it reaches that point by (`None`: it stands there). Checks the slot was refreshed.
    pub(crate) fn own(
        &self,
        obs: &Observation<'_>,
        v: VehicleId,
        waiting_at: Option<IntersectionId>,
        out: &mut [f32],
    ) -> (IntersectionId, Option<LinkId>) {
        assert_eq!(
            self.estimates.len(),
            obs.network.num_links(),
            "Encoder::refresh not called"
        );
        let net = obs.network;
        let bs = obs.bs;
        let veh = bs.vehicle(v);
        let (point, to_point_s, by) = Self::decision_point(obs, v, waiting_at);
        let came = match waiting_at {
            Some(at) => veh.came_into(net, at),
            None => by,
        };
        let offset_frac = match veh.reported {
            Position::On { link, offset_m } => offset_m / net.link(link).length_m,
            Position::At(_) => 0.0,
        };
        let own = [
            bs.aoi(v) as f64 / self.aoi_scale_slots,
            waiting_at.is_some() as u8 as f64,
            offset_frac,
            (to_point_s + self.ff(point, veh.destination)) / self.time_scale_s,
            bs.active_count() as f64 / obs.rbs.max(1) as f64 / self.aoi_scale_slots,
            bs.mean_aoi_slots() / self.aoi_scale_slots,
        ];
        for (o, x) in out.iter_mut().zip(own) {
            *o = feature(x);
        }
        (point, came)
    }

    /// The six features of one candidate link `l` for a CV heading to `dest` (zeros where
    /// there is no candidate).
    pub(crate) fn link_slot(
        &self,
        obs: &Observation<'_>,
        l: Option<LinkId>,
        dest: IntersectionId,
        slot: &mut [f32],
    ) {
        let Some(l) = l else {
            slot.fill(0.0);
            return;
        };
        let ts = self.time_scale_s;
        let e = &self.estimates[l.index()];
        let link = obs.network.link(l);
        // T̂, F̂/Ĉ and sd(T̂) are heavy-tailed (BPR's 4th power): log-compressed.
        let f = [
            1.0,
            (e.travel_time_s / ts).ln_1p(),
            (e.flow / e.capacity.max(1e-9)).ln_1p(),
            e.aoi_sum_slots * obs.bs.config().slot_s / link.free_flow_s,
            self.ff(link.to, dest) / ts,
            (e.travel_time_std_s / ts).ln_1p(),
        ];
        for (o, x) in slot.iter_mut().zip(f) {
            *o = feature(x);
        }
    }

    /// Size of the central encoding for a cell of `vehicles` CVs.
    pub fn central_obs_dim(vehicles: usize, network: &Network) -> usize {
        vehicles * CENTRAL_PER_CV + network.num_links() * CENTRAL_PER_LINK
    }

    /// Size of the central action for `vehicles` CVs and `rbs` RBs.
    pub fn central_act_dim(vehicles: usize, rbs: usize) -> usize {
        vehicles * (4 + rbs)
    }

    fn norm_xy(&self, x: f64, y: f64) -> (f64, f64) {
        let (x0, y0, x1, y1) = self.bounds;
        (
            (x - x0) / (x1 - x0).max(1e-9),
            (y - y0) / (y1 - y0).max(1e-9),
        )
    }

    fn reported_xy(&self, net: &Network, p: Position) -> (f64, f64) {
        match p {
            Position::At(m) => {
                let i = net.intersection(m);
                self.norm_xy(i.x_m, i.y_m)
            }
            Position::On { link, offset_m } => {
                let l = net.link(link);
                let (a, b) = (net.intersection(l.from), net.intersection(l.to));
                let f = (offset_m / l.length_m).clamp(0.0, 1.0);
                self.norm_xy(a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m))
            }
        }
    }

    /// Writes the central encoding (length [`Encoder::central_obs_dim`]). Call
    /// [`Encoder::refresh`] first. CVs are the BS's vehicles in id order.
    pub fn central(&self, obs: &Observation<'_>, out: &mut [f32]) {
        let net = obs.network;
        let bs = obs.bs;
        let vehicles = bs.vehicles();
        assert_eq!(
            out.len(),
            Self::central_obs_dim(vehicles.len(), net),
            "central feature buffer"
        );
        for (i, veh) in vehicles.iter().enumerate() {
            let row = &mut out[i * CENTRAL_PER_CV..(i + 1) * CENTRAL_PER_CV];
            if !veh.active {
                row.fill(0.0);
                row[7] = 1.0;
                continue;
            }
            let (x, y) = self.reported_xy(net, veh.reported);
            let d = net.intersection(veh.destination);
            let (dx, dy) = self.norm_xy(d.x_m, d.y_m);
            let (nx, ny) = match veh.next_hop {
                Some(m) => {
                    let n = net.intersection(m);
                    self.norm_xy(n.x_m, n.y_m)
                }
                None => (-1.0, -1.0),
            };
            let aoi = bs.aoi(VehicleId::from_index(i)) as f64 / self.aoi_scale_slots;
            for (o, v) in row.iter_mut().zip([x, y, dx, dy, nx, ny, aoi, 0.0]) {
                *o = feature(v);
            }
        }
        let base = vehicles.len() * CENTRAL_PER_CV;
        for (l, e) in self.estimates.iter().enumerate() {
            let link = net.link(LinkId::from_index(l));
            let row = &mut out[base + l * CENTRAL_PER_LINK..base + (l + 1) * CENTRAL_PER_LINK];
            row[0] = feature(e.aoi_sum_slots * bs.config().slot_s / link.free_flow_s);
            row[1] = feature(e.capacity / link.capacity);
            row[2] = feature((e.travel_time_s / self.time_scale_s).ln_1p());
        }
    }
}

/// The waiting intersection of each active CV (None when it is on a link), in id order.
pub fn active_rows(obs: &Observation<'_>) -> (Vec<VehicleId>, Vec<Option<IntersectionId>>) {
    let mut waiting_at = vec![None; obs.bs.vehicles().len()];
    for Decision { vehicle, at, .. } in obs.decisions {
        waiting_at[vehicle.index()] = Some(*at);
    }
    let rows: Vec<VehicleId> = obs
        .bs
        .vehicles()
        .iter()
        .enumerate()
        .filter(|(_, v)| v.active)
        .map(|(i, _)| VehicleId::from_index(i))
        .collect();
    let waiting = rows.iter().map(|v| waiting_at[v.index()]).collect();
    (rows, waiting)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::decode::test_grid::env;
    use crate::policy::{Action, NextHop};

    fn scales(time_s: f64, aoi_slots: f64) -> RewardScales {
        RewardScales { time_s, aoi_slots }
    }

    #[test]
    fn a_next_hop_moves_the_decision_point_before_the_next_report() {
        let mut e = env();
        let obs = e.observation();
        let d = obs.decisions[0];
        let net = e.network().clone();
        let mut enc = Encoder::new(&net, scales(net.mean_free_flow_s(), 4.0));
        enc.refresh(&obs);
        let mut before = [0f32; PER_VEHICLE_OBS_DIM];
        enc.per_vehicle(&obs, d.vehicle, Some(d.at), &mut before);
        // Send it the wrong way (the direction with the largest remaining free-flow time).
        let worst = net
            .outgoing(d.at)
            .iter()
            .max_by(|a, b| {
                let c =
                    |l: &LinkId| net.link(*l).free_flow_s + enc.ff(net.link(*l).to, d.destination);
                c(a).total_cmp(&c(b))
            })
            .copied()
            .unwrap();
        let next = net.link(worst).to;
        let a = Action {
            next_hops: vec![NextHop {
                vehicle: d.vehicle,
                next,
            }],
            grants: vec![],
        };
        e.step(&a).unwrap();
        let obs = e.observation();
        enc.refresh(&obs);
        let mut after = [0f32; PER_VEHICLE_OBS_DIM];
        enc.per_vehicle(&obs, d.vehicle, None, &mut after);
        let ts = net.mean_free_flow_s() as f32;
        let want = (net.link(worst).free_flow_s + enc.ff(next, d.destination)) as f32 / ts;
        assert!((after[3] - want).abs() < 1e-4, "{} vs {want}", after[3]);
        assert!(
            after[3] >= before[3],
            "a detour never shortens the remaining time"
        );
    }

    #[test]
    fn features_are_finite_and_sized_for_any_cv() {
        let mut e = env();
        let net = e.network().clone();
        let mut enc = Encoder::new(&net, scales(net.mean_free_flow_s(), 4.0));
        let mut p = crate::policy::analytic(
            "travel-time",
            "round-robin",
            &net,
            crate::policy::RouterParams::default(),
            1,
        )
        .unwrap();
        let mut a = Action::default();
        for _ in 0..300 {
            use crate::policy::Policy;
            let obs = e.observation();
            enc.refresh(&obs);
            let (rows, waiting) = active_rows(&obs);
            let mut f = [0f32; PER_VEHICLE_OBS_DIM];
            for (v, w) in rows.iter().zip(&waiting) {
                enc.per_vehicle(&obs, *v, *w, &mut f);
                assert!(
                    f.iter().all(|x| x.is_finite() && x.abs() <= FEATURE_CLIP),
                    "{f:?}"
                );
                // Feasibility flags match the network at the decision point.
                let n_feasible = (0..4)
                    .filter(|d| f[PER_VEHICLE_OWN + d * PER_VEHICLE_PER_DIR] == 1.0)
                    .count();
                assert!((2..=4).contains(&n_feasible));
            }
            let mut c = vec![0f32; Encoder::central_obs_dim(40, &net)];
            enc.central(&obs, &mut c);
            assert!(c.iter().all(|x| x.is_finite()));
            p.act_into(&obs, &mut a).unwrap();
            e.step(&a).unwrap();
        }
        assert_eq!(Encoder::central_obs_dim(40, &net), 40 * 8 + 48 * 3);
        assert_eq!(Encoder::central_act_dim(40, 10), 560);
    }
}

mod per_link;
pub use per_link::{per_link_act_dim, per_link_obs_dim, PER_LINK_HEAD_IN};
