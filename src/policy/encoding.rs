//! Observation encodings and action decodings for learned policies (DESIGN.md §2).
//!
//! - **per-vehicle** (scales to any fleet and any network): one actor shared by all CVs. Each
//!   CV's input ([`PER_VEHICLE_OBS_DIM`] = 30 floats) is its own state and the BS's estimates of
//!   the up-to-four candidate links out of the intersection where it decides next; its output
//!   ([`PER_VEHICLE_ACT_DIM`] = 5) is 4 direction scores (N, E, S, W) and one RB priority.
//! - **central** (the paper's): one vector for the whole cell — per CV its reported position,
//!   destination, selected next intersection, AoI and arrival flag; per link its AoI, Ĉ and T̂
//!   — for a fixed V and network; the output has 4 direction scores and N RB scores per CV.
//!
//! Decoding (paper §III): the next hop is the argmax over feasible directions (infeasible ones
//! masked); RBs go by greedy matching, each RB and each CV used once, all RBs used while enough
//! CVs are active — so C1/C2 hold by construction. Every feature is normalised by the
//! scenario's time scale (mean free-flow time) or AoI scale (V/N), so one encoding serves every
//! scenario. The exact layout is a contract with trained files: `docs/POLICY_FORMAT.md`.

use super::route_decoding::{RouteDecoder, RouteDecoding};
use super::{Action, Decision, NextHop, Observation};
use crate::model::radio::{greedy_by_priority, greedy_matching};
use crate::model::routing::free_flow_table;
use crate::model::{Direction, IntersectionId, LinkEstimate, LinkId, Network, Position, VehicleId};
use serde::{Deserialize, Serialize};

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
    /// `time_scale_s`: travel-time normaliser (the reward's); `aoi_scale_slots`: AoI normaliser.
    pub fn new(network: &Network, time_scale_s: f64, aoi_scale_slots: f64) -> Self {
        Encoder {
            ff_to: free_flow_table(network),
            m: network.num_intersections(),
            time_scale_s,
            aoi_scale_slots,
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
        assert_eq!(
            self.estimates.len(),
            obs.network.num_links(),
            "Encoder::refresh not called"
        );
        let net = obs.network;
        let bs = obs.bs;
        let veh = bs.vehicle(v);
        let ts = self.time_scale_s;
        let (point, to_point_s, _) = Self::decision_point(obs, v, waiting_at);
        let offset_frac = match veh.reported {
            Position::On { link, offset_m } => offset_m / net.link(link).length_m,
            Position::At(_) => 0.0,
        };
        let own = [
            bs.aoi(v) as f64 / self.aoi_scale_slots,
            waiting_at.is_some() as u8 as f64,
            offset_frac,
            (to_point_s + self.ff(point, veh.destination)) / ts,
            bs.active_count() as f64 / obs.rbs.max(1) as f64 / self.aoi_scale_slots,
            bs.mean_aoi_slots() / self.aoi_scale_slots,
        ];
        for (o, x) in out.iter_mut().zip(own) {
            *o = feature(x);
        }
        for d in Direction::ALL {
            let base = PER_VEHICLE_OWN + d.index() * PER_VEHICLE_PER_DIR;
            let slot = &mut out[base..base + PER_VEHICLE_PER_DIR];
            match net.outgoing_in(point, d) {
                None => slot.fill(0.0),
                Some(l) => {
                    let e = &self.estimates[l.index()];
                    let link = net.link(l);
                    // T̂, F̂/Ĉ and sd(T̂) are heavy-tailed (BPR's 4th power): log-compressed.
                    let f = [
                        1.0,
                        (e.travel_time_s / ts).ln_1p(),
                        (e.flow / e.capacity.max(1e-9)).ln_1p(),
                        e.aoi_sum_slots * bs.config().slot_s / link.free_flow_s,
                        self.ff(link.to, veh.destination) / ts,
                        (e.travel_time_std_s / ts).ln_1p(),
                    ];
                    for (o, x) in slot.iter_mut().zip(f) {
                        *o = feature(x);
                    }
                }
            }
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

/// How the per-vehicle actor's fifth output `o ∈ [−1, 1]` ranks CVs for RBs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RbDecoding {
    /// The paper's: `o` is the priority itself. From scratch a shared actor maps most CVs to
    /// nearly the same priority, and with 100 CVs per RB (`congested`) it starves some of them:
    /// measured mean AoI 2× the round-robin bound after 24,000 SAC updates (docs/RESULTS.md).
    #[default]
    Priority,
    /// `o` scales the CV's staleness: priority = `(A_v + 1)·e^o`. An actor that outputs 0 is
    /// max-age-first — AoI-optimal while the fleet is whole — and the learned part is a
    /// departure from it (a CV ranked as if up to e ≈ 2.7× staler or fresher), e.g. to refresh
    /// CVs on links where a stale picture misleads routing.
    AoiWeighted,
}

impl RbDecoding {
    /// The CLI and file name of the decoding.
    pub fn name(self) -> &'static str {
        match self {
            RbDecoding::Priority => "priority",
            RbDecoding::AoiWeighted => "aoi-weighted",
        }
    }

    /// The RB priority of a CV of AoI `aoi_slots` for actor output `o`.
    pub fn priority(self, o: f32, aoi_slots: u64) -> f64 {
        match self {
            RbDecoding::Priority => o as f64,
            RbDecoding::AoiWeighted => (aoi_slots as f64 + 1.0) * (o as f64).exp(),
        }
    }
}

impl std::str::FromStr for RbDecoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "priority" => Ok(RbDecoding::Priority),
            "aoi-weighted" => Ok(RbDecoding::AoiWeighted),
            _ => Err(format!(
                "unknown RB decoding {s:?} (expected priority or aoi-weighted)"
            )),
        }
    }
}

/// The feasible direction with the highest score at `at` (NaN scores rank lowest; ties go
/// N, E, S, W). `None` only if `at` has no outgoing link.
pub fn masked_argmax(
    network: &Network,
    at: IntersectionId,
    scores: &[f32],
) -> Option<IntersectionId> {
    assert!(scores.len() >= 4, "four direction scores");
    min_direction(network, at, |d| {
        let s = scores[d.index()];
        if s.is_nan() {
            f64::INFINITY
        } else {
            -f64::from(s)
        }
    })
}

/// The feasible direction out of `at` with the lowest `key` (ties go N, E, S, W): the one
/// loop behind both next-hop decodings. `None` only if `at` has no outgoing link.
pub fn min_direction(
    network: &Network,
    at: IntersectionId,
    mut key: impl FnMut(Direction) -> f64,
) -> Option<IntersectionId> {
    let mut best: Option<(f64, LinkId)> = None;
    for d in Direction::ALL {
        if let Some(l) = network.outgoing_in(at, d) {
            let k = key(d);
            if best.is_none_or(|(b, _)| k < b) {
                best = Some((k, l));
            }
        }
    }
    best.map(|(_, l)| network.link(l).to)
}

/// How per-vehicle actor outputs become an action: the RB ranking and the next-hop decoder
/// (which keeps a per-slot Dijkstra cache, hence `&mut`). Both are saved in a policy file.
#[derive(Clone, Debug, Default)]
pub struct PerVehicleDecoding {
    pub rb: RbDecoding,
    pub route: RouteDecoder,
}

impl PerVehicleDecoding {
    pub fn new(rb: RbDecoding, route: RouteDecoding) -> Self {
        PerVehicleDecoding {
            rb,
            route: RouteDecoder::new(route),
        }
    }

    /// The same with the next-hop decoder's guard set (it applies to residual decodings).
    pub fn with_route_guard(mut self, guard: super::route_guard::RouteGuard) -> Self {
        self.route.set_guard(guard);
        self
    }
}

/// Decodes per-vehicle actor outputs into an action. `rows[i]` is the vehicle whose output is
/// `out[i·5..]`; `waiting[i]` its waiting intersection, if any; `estimates` the slot's link
/// estimates (the encoding's, [`Encoder::estimates`]); `dec` how outputs 1–4 pick a next hop
/// and output 5 ranks CVs.
pub fn decode_per_vehicle(
    obs: &Observation<'_>,
    estimates: &[LinkEstimate],
    rows: &[VehicleId],
    waiting: &[Option<IntersectionId>],
    out: &[f32],
    dec: &mut PerVehicleDecoding,
    action: &mut Action,
) {
    assert_eq!(
        out.len(),
        rows.len() * PER_VEHICLE_ACT_DIM,
        "per-vehicle actor output"
    );
    action.clear();
    if dec.route.kind().is_residual() && waiting.iter().any(Option::is_some) {
        dec.route
            .begin_slot(obs.network, estimates, obs.bs.config().slot_s);
    }
    let n = obs.bs.vehicles().len();
    let mut priority = vec![f64::NEG_INFINITY; n];
    let mut staleness = vec![0.0; n];
    let mut eligible = vec![false; n];
    for (i, (&v, w)) in rows.iter().zip(waiting).enumerate() {
        let o = &out[i * PER_VEHICLE_ACT_DIM..(i + 1) * PER_VEHICLE_ACT_DIM];
        let veh = obs.bs.vehicle(v);
        if let Some(at) = *w {
            if let Some(next) = dec
                .route
                .next_hop(obs.network, at, veh.destination, &o[..4])
            {
                action.next_hops.push(NextHop { vehicle: v, next });
            }
        }
        let aoi = obs.bs.aoi(v);
        priority[v.index()] = dec.rb.priority(o[4], aoi);
        staleness[v.index()] = aoi as f64;
        eligible[v.index()] = veh.active;
    }
    greedy_by_priority(
        &priority,
        &staleness,
        &eligible,
        obs.rbs,
        &mut action.grants,
    );
}

/// Decodes the central actor output (`V·(4 + N)`: per CV 4 direction scores then N RB scores).
pub fn decode_central(obs: &Observation<'_>, out: &[f32], action: &mut Action) {
    let vehicles = obs.bs.vehicles();
    let per = 4 + obs.rbs;
    assert_eq!(out.len(), vehicles.len() * per, "central actor output");
    action.clear();
    for d in obs.decisions {
        let o = &out[d.vehicle.index() * per..][..4];
        if let Some(next) = masked_argmax(obs.network, d.at, o) {
            action.next_hops.push(NextHop {
                vehicle: d.vehicle,
                next,
            });
        }
    }
    let mut scores = Vec::with_capacity(vehicles.len() * obs.rbs);
    for v in 0..vehicles.len() {
        scores.extend(out[v * per + 4..(v + 1) * per].iter().map(|&x| x as f64));
    }
    let eligible: Vec<bool> = vehicles.iter().map(|v| v.active).collect();
    greedy_matching(&scores, &eligible, obs.rbs, &mut action.grants);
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
    use crate::model::radio::GrantChecker;
    use crate::sim::{Environment, Scenario};
    use proptest::prelude::*;

    fn env() -> Environment {
        Environment::new(Scenario::from_toml("name = \"e\"", std::path::Path::new(".")).unwrap())
            .unwrap()
    }

    #[test]
    fn masked_argmax_never_picks_a_missing_direction() {
        let e = env();
        let net = e.network();
        // Intersection 0 is the south-west corner: only North and East exist.
        let at = IntersectionId(0);
        let pick = masked_argmax(net, at, &[0.0, 0.1, 9.0, 9.0]).unwrap();
        assert_eq!(
            pick,
            net.link(net.outgoing_in(at, Direction::East).unwrap()).to
        );
        let pick = masked_argmax(net, at, &[f32::NAN, f32::NAN, 9.0, 9.0]).unwrap();
        assert!(net.link_between(at, pick).is_some());
    }

    proptest! {
        #[test]
        fn decoded_actions_are_always_valid(
            out in proptest::collection::vec(-1.0f32..1.0, 40 * 5),
            weighted in any::<bool>(),
            residual in any::<bool>(),
        ) {
            let rb = if weighted { RbDecoding::AoiWeighted } else { RbDecoding::Priority };
            let route = if residual { RouteDecoding::Residual } else { RouteDecoding::Argmax };
            let mut e = env();
            let obs = e.observation();
            let (rows, waiting) = active_rows(&obs);
            let mut est = Vec::new();
            obs.bs.estimate_all(obs.network, &mut est);
            let mut a = Action::default();
            let mut dec = PerVehicleDecoding::new(rb, route);
            decode_per_vehicle(&obs, &est, &rows, &waiting, &out, &mut dec, &mut a);
            prop_assert_eq!(a.next_hops.len(), obs.decisions.len());
            prop_assert_eq!(a.grants.len(), 10);
            let bs = obs.bs;
            prop_assert!(GrantChecker::default().check(&a.grants, 10, 40, |v| bs.vehicle(v).active).is_ok());
            prop_assert!(e.step(&a).is_ok());
        }

        #[test]
        fn decoded_central_actions_are_always_valid(out in proptest::collection::vec(-1.0f32..1.0, 40 * 14)) {
            let mut e = env();
            let obs = e.observation();
            let mut a = Action::default();
            decode_central(&obs, &out, &mut a);
            prop_assert_eq!(a.grants.len(), 10);
            prop_assert!(e.step(&a).is_ok());
        }
    }

    #[test]
    fn a_next_hop_moves_the_decision_point_before_the_next_report() {
        let mut e = env();
        let obs = e.observation();
        let d = obs.decisions[0];
        let net = e.network().clone();
        let mut enc = Encoder::new(&net, net.mean_free_flow_s(), 4.0);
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
        let mut enc = Encoder::new(&net, net.mean_free_flow_s(), 4.0);
        let mut p = crate::policy::analytic(
            "travel-time",
            "round-robin",
            &net,
            crate::policy::RouterParams { aoi_penalty: 0.5 },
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

    /// Under each residual decoding, an actor that outputs 0 hops exactly like its analytic
    /// base router for 600 slots (`aoi-aware` at a λ unlike the scenario's, which the decoding
    /// must not read). Returns how many of those hops plain `residual` (Dijkstra on T̂) would
    /// have picked differently, so a test can show its base is not T̂ in disguise.
    fn assert_zero_actor_routes_like(route: RouteDecoding, router: &str, lambda: f64) -> usize {
        use crate::policy::Policy;
        let mut e = env();
        let mut router = crate::policy::analytic(
            router,
            "max-age-first",
            e.network(),
            crate::policy::RouterParams {
                aoi_penalty: lambda,
            },
            1,
        )
        .unwrap();
        let mut dec = PerVehicleDecoding::new(RbDecoding::AoiWeighted, route);
        let mut plain = PerVehicleDecoding::new(RbDecoding::AoiWeighted, RouteDecoding::Residual);
        let mut enc = Encoder::new(e.network(), 30.0, 4.0);
        let (mut a, mut b, mut decided, mut unlike_plain) =
            (Action::default(), Action::default(), 0, 0);
        for _ in 0..600 {
            let obs = e.observation();
            enc.refresh(&obs);
            let (rows, waiting) = active_rows(&obs);
            let zeros = vec![0f32; rows.len() * PER_VEHICLE_ACT_DIM];
            decode_per_vehicle(
                &obs,
                enc.estimates(),
                &rows,
                &waiting,
                &zeros,
                &mut dec,
                &mut a,
            );
            let est = enc.estimates();
            decode_per_vehicle(&obs, est, &rows, &waiting, &zeros, &mut plain, &mut b);
            let mut want = router.act(&obs).unwrap().next_hops;
            want.sort_by_key(|h| h.vehicle.0);
            a.next_hops.sort_by_key(|h| h.vehicle.0);
            b.next_hops.sort_by_key(|h| h.vehicle.0);
            assert_eq!(a.next_hops, want, "{route}");
            decided += a.next_hops.len();
            unlike_plain += a
                .next_hops
                .iter()
                .zip(&b.next_hops)
                .filter(|(x, y)| x != y)
                .count();
            e.step(&a).unwrap();
        }
        assert!(decided > 20, "only {decided} next hops in 600 slots");
        unlike_plain
    }

    #[test]
    fn a_zero_actor_under_residual_decoding_routes_like_the_travel_time_router() {
        assert_eq!(
            assert_zero_actor_routes_like(RouteDecoding::Residual, "travel-time", 0.5),
            0
        );
    }

    #[test]
    fn a_zero_actor_under_residual_aoi_aware_decoding_routes_like_the_aoi_aware_router() {
        let lambda = crate::policy::route_decoding::AoiPenalty::new(8.0).unwrap();
        let unlike = assert_zero_actor_routes_like(
            RouteDecoding::ResidualAoiAware(lambda),
            "aoi-aware",
            8.0,
        );
        assert!(unlike > 0, "the aoi-aware base never left Dijkstra on T̂");
    }

    #[test]
    fn aoi_weighted_decoding_of_a_zero_output_is_max_age_first() {
        use crate::policy::Policy;
        let mut e = env();
        let mut a = Action::default();
        let mut router = crate::policy::analytic(
            "travel-time",
            "round-robin",
            e.network(),
            crate::policy::RouterParams { aoi_penalty: 0.5 },
            1,
        )
        .unwrap();
        // Grant CVs 0..9 for a few slots so the fleet's ages differ.
        for _ in 0..3 {
            let obs = e.observation();
            a.clear();
            a.grants = (0..10)
                .map(|i| crate::model::radio::Grant {
                    vehicle: VehicleId(i),
                    rb: crate::model::RbId::from_index(i as usize),
                })
                .collect();
            a.next_hops = router.act(&obs).unwrap().next_hops;
            e.step(&a).unwrap();
        }
        let obs = e.observation();
        let (rows, waiting) = active_rows(&obs);
        let zeros = vec![0f32; rows.len() * PER_VEHICLE_ACT_DIM];
        let mut est = Vec::new();
        obs.bs.estimate_all(obs.network, &mut est);
        let mut dec = PerVehicleDecoding::new(RbDecoding::AoiWeighted, RouteDecoding::Argmax);
        decode_per_vehicle(&obs, &est, &rows, &waiting, &zeros, &mut dec, &mut a);
        let min_granted = a
            .grants
            .iter()
            .map(|g| obs.bs.aoi(g.vehicle))
            .min()
            .unwrap();
        let max_left = rows
            .iter()
            .filter(|v| !a.grants.iter().any(|g| g.vehicle == **v))
            .map(|v| obs.bs.aoi(*v))
            .max()
            .unwrap();
        assert!(min_granted >= max_left, "{min_granted} < {max_left}");
        assert!(
            a.grants.iter().all(|g| g.vehicle.0 >= 10),
            "the fresh CVs wait"
        );
        // The learned part is bounded: the largest output does not lift a fresh CV above
        // much staler ones.
        let mut out = zeros.clone();
        out[4] = 1.0; // row 0: CV 0, AoI 0 → (0 + 1)·e ≈ 2.7 vs the stale CVs' (8 + 1)·1
        decode_per_vehicle(&obs, &est, &rows, &waiting, &out, &mut dec, &mut a);
        assert!(
            !a.grants.iter().any(|g| g.vehicle.0 == 0),
            "e^1 does not lift AoI 0 past AoI 8"
        );
        assert_eq!(RbDecoding::AoiWeighted.priority(1.0, 2), 3.0 * 1f64.exp());
        assert_eq!(
            "aoi-weighted".parse::<RbDecoding>(),
            Ok(RbDecoding::AoiWeighted)
        );
        assert!("fifo".parse::<RbDecoding>().unwrap_err().contains("fifo"));
    }
}
