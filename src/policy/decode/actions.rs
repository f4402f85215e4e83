//! Per-vehicle and central actor outputs → one slot's [`Action`].
//!
//! Paper §III-A ("General Setup"): the continuous action is mapped to discrete decisions in
//! the environment — the next intersection by an argmax over the feasible candidates, and RBs
//! so that each RB goes to at most one CV (C1/C2 of §II-B hold by construction: greedy
//! matching, highest score first, each RB and each CV used once, all RBs used while enough CVs
//! are active). The per-vehicle next hops go through [`SlotDecoder`], the path the server
//! takes too (`decode::slot`). Pure: no I/O, no tch.

use super::{RbDecoding, RouteDecoding, RouteGuard, SlotDecoder};
use crate::model::radio::{greedy_by_priority, greedy_matching};
use crate::model::{IntersectionId, LinkEstimate, VehicleId};
use crate::policy::slots::SlotLayout;
use crate::policy::{Action, NextHop, Observation};

/// How per-vehicle actor outputs become an action: the RB ranking, the next-hop decoding and
/// its guard (all three saved in a policy file), and the per-slot decoding state (hence
/// `&mut` to decode).
#[derive(Clone, Debug, Default)]
pub struct PerVehicleDecoding {
    pub rb: RbDecoding,
    pub route: RouteDecoding,
    /// The guard a residual decoding applies (`none` unless set; ignored under `argmax`).
    pub guard: RouteGuard,
    /// Which candidate out-link each score is (compass unless set: the `per-vehicle`
    /// encoding's; a `per-link` policy's is its network's, `SlotLayout::for_network`).
    pub layout: SlotLayout,
    slot: SlotDecoder,
}

impl PerVehicleDecoding {
    /// The decoding a policy file names, without a route guard.
    pub fn new(rb: RbDecoding, route: RouteDecoding) -> Self {
        PerVehicleDecoding {
            rb,
            route,
            ..Default::default()
        }
    }

    /// The same with the next-hop decoder's guard set (it applies to residual decodings).
    pub fn with_route_guard(mut self, guard: RouteGuard) -> Self {
        self.guard = guard;
        self
    }

    /// The same with the scores' slot layout set.
    pub fn with_layout(mut self, layout: SlotLayout) -> Self {
        self.layout = layout;
        self
    }

    /// Values per row of actor output: a score per slot, then the RB output.
    pub fn row_len(&self) -> usize {
        self.layout.width() + 1
    }
}

/// Decodes per-vehicle (or `per-link`) actor outputs into an action. `rows[i]` is the vehicle
/// whose output is `out[i·r..]`, `r` = [`PerVehicleDecoding::row_len`] (5 under the compass
/// layout); `waiting[i]` its waiting intersection, if any; `estimates` the slot's link
/// estimates (the encoding's, `Encoder::estimates`); `dec` how outputs 1–4 pick a next hop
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
    let r = dec.row_len();
    assert_eq!(out.len(), rows.len() * r, "per-vehicle actor output");
    action.clear();
    let net = obs.network;
    if dec.route.is_residual() && waiting.iter().any(Option::is_some) {
        dec.slot.begin_slot(net, estimates, obs.bs.config().slot_s);
    }
    let n = obs.bs.vehicles().len();
    let mut priority = vec![f64::NEG_INFINITY; n];
    let mut staleness = vec![0.0; n];
    let mut eligible = vec![false; n];
    for (i, (&v, w)) in rows.iter().zip(waiting).enumerate() {
        let o = &out[i * r..(i + 1) * r];
        let veh = obs.bs.vehicle(v);
        if let Some(at) = *w {
            let came = veh.came_into(net, at);
            let prepared = dec
                .slot
                .prepare(net, dec.route, at, came, veh.destination, dec.layout);
            if let Some(next) = prepared.pick(net, &o[..r - 1], dec.guard) {
                action.next_hops.push(NextHop { vehicle: v, next });
            }
        }
        let aoi = obs.bs.aoi(v);
        priority[v.index()] = dec.rb.priority(o[r - 1], aoi);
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

/// Decodes the central actor output (`V·(4 + N)`: per CV 4 direction scores then N RB scores):
/// the paper's masked argmax and greedy (CV, RB) matching.
pub fn decode_central(obs: &Observation<'_>, out: &[f32], action: &mut Action) {
    let vehicles = obs.bs.vehicles();
    let per = 4 + obs.rbs;
    assert_eq!(out.len(), vehicles.len() * per, "central actor output");
    action.clear();
    for d in obs.decisions {
        let o = &out[d.vehicle.index() * per..][..4];
        if let Some(next) = super::masked_argmax(obs.network, d.at, d.came, o) {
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

#[cfg(test)]
mod tests {
    use super::super::test_grid::env;
    use super::*;
    use crate::model::radio::GrantChecker;
    use crate::policy::encoding::{active_rows, Encoder, PER_VEHICLE_ACT_DIM};
    use proptest::prelude::*;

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
                ..Default::default()
            },
            1,
        )
        .unwrap();
        let mut dec = PerVehicleDecoding::new(RbDecoding::AoiWeighted, route);
        let mut plain = PerVehicleDecoding::new(RbDecoding::AoiWeighted, RouteDecoding::Residual);
        let mut enc = Encoder::new(
            e.network(),
            crate::sim::RewardScales {
                time_s: 30.0,
                aoi_slots: 4.0,
            },
        );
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
        let lambda = crate::policy::decode::AoiPenalty::new(8.0).unwrap();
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
            crate::policy::RouterParams::default(),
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
