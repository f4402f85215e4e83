//! `aoi-guaranteed`: an RB scheduler that keeps every CV's AoI under a bound and spends the
//! rest of the RBs on the reports worth most (issue #27 §3; the paper's "AoI-guaranteed").
//!
//! Each slot, with `B` the bound in slots:
//!
//! 1. **Guarantee.** A CV with AoI `a` must be granted within `B − a` slots (its slack) or its
//!    AoI passes `B`. Over the next `h` slots (this one and `h − 1` more) the BS has `N·h` RBs;
//!    a CV granted now needs none again before `B + 1` slots. So the CVs that *must* be granted
//!    now are the `max_h (#{slack < h} − N·(h − 1))` of least slack, `h = 1..=B + 1` —
//!    earliest-deadline-first for unit jobs on N identical machines, which meets every deadline
//!    whenever any schedule does (Liu & Layland 1973; for unit jobs, Jackson's rule). Every
//!    other RB only lowers future demand, so the bound holds from any state that satisfies the
//!    condition, e.g. any fleet of at most `N·(B + 1)` CVs all reported once.
//! 2. **Value.** The remaining RBs go to the CVs of highest Whittle index `α·a·(a + 1)/2` —
//!    the index for weighted-AoI minimisation on reliable channels (Kadota, Sinha,
//!    Uysal-Biyikoglu, Singh, Modiano, "Scheduling policies for minimizing age of information
//!    in broadcast wireless networks", IEEE/ACM ToN 2018). The weight says what a report is worth
//!    to routing: `α = (1 + σ̂_l/ft_l)·(1 + F̂_l)` for the link `l` the BS places the CV on — its
//!    estimate's AoI-scaled uncertainty relative to free flow, times the CVs the BS places there
//!    (the routes that use it) — and 1 for a CV at an intersection.
//!
//! The bound: `B = 2·⌈V/N⌉ − 1` for the V CVs active now — every CV reports at least once every
//! two round-robin cycles (round-robin's own worst case is `⌈V/N⌉ − 1`), and about half the RBs
//! are free for value. [`AoiGuaranteed::with_bound`] fixes it instead.

use super::{Observation, Scheduler};
use crate::model::{Grant, Position, RbId, VehicleId};

/// The scheduler (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct AoiGuaranteed {
    bound: Option<u64>,
    /// Scratch, reused slot to slot: (slack, id) of the active CVs, (Whittle index, id) of
    /// those left for value, CVs by the horizon their slack falls within.
    slack: Vec<(i64, u32)>,
    value: Vec<(f64, u32)>,
    count: Vec<usize>,
    /// α per link this slot (NaN: not needed yet) and the links set, so each link's
    /// estimate is taken once a slot however many CVs are on it.
    link_weight: Vec<f64>,
    touched: Vec<u32>,
}

impl AoiGuaranteed {
    /// A scheduler that keeps every CV's AoI at most `bound` slots, when that is feasible.
    pub fn with_bound(bound: u64) -> Self {
        AoiGuaranteed {
            bound: Some(bound),
            ..Default::default()
        }
    }

    /// The bound this slot: fixed, or `2·⌈V/N⌉ − 1`.
    pub fn bound(&self, active: usize, rbs: usize) -> u64 {
        self.bound
            .unwrap_or_else(|| (2 * active.div_ceil(rbs.max(1))).max(1) as u64 - 1)
    }
}

impl Scheduler for AoiGuaranteed {
    fn name(&self) -> &'static str {
        "aoi-guaranteed"
    }

    fn schedule(&mut self, obs: &Observation<'_>, out: &mut Vec<Grant>) {
        let bs = obs.bs;
        let n = obs.rbs;
        self.slack.clear();
        self.slack.extend(
            bs.vehicles()
                .iter()
                .enumerate()
                .filter(|(_, v)| v.active)
                .map(|(i, _)| (0, i as u32)),
        );
        if self.slack.is_empty() || n == 0 {
            return;
        }
        let b = self.bound(self.slack.len(), n);
        for s in &mut self.slack {
            s.0 = b as i64 - bs.aoi(VehicleId(s.1)) as i64;
        }
        // Must now: max over h = 1..=B+1 of #{slack < h} − N·(h − 1).
        let horizon = (b + 1) as usize;
        self.count.clear();
        self.count.resize(horizon + 1, 0);
        for &(s, _) in &self.slack {
            // slack < h ⇔ h ≥ slack + 1; a negative slack counts from h = 1.
            let h = (s.max(0) + 1) as usize;
            if h <= horizon {
                self.count[h] += 1;
            }
        }
        let (mut below, mut must) = (0usize, 0usize);
        for h in 1..=horizon {
            below += self.count[h];
            must = must.max(below.saturating_sub(n * (h - 1)));
        }
        let must = must.min(n).min(self.slack.len());
        self.slack.sort_unstable_by_key(|&(s, id)| (s, id));
        let mut grant = |id: u32| {
            let rb = RbId::from_index(out.len());
            out.push(Grant {
                vehicle: VehicleId(id),
                rb,
            });
        };
        self.slack[..must].iter().for_each(|&(_, id)| grant(id));
        // Value for the rest.
        let rest = (n - must).min(self.slack.len() - must);
        if rest > 0 {
            self.value.clear();
            self.link_weight.resize(obs.network.num_links(), f64::NAN);
            for &(s, id) in &self.slack[must..] {
                let a = (b as i64 - s) as f64; // the AoI, from its slack
                let w = match obs.bs.vehicle(VehicleId(id)).reported {
                    Position::On { link, .. } => {
                        let slot = &mut self.link_weight[link.index()];
                        if slot.is_nan() {
                            *slot = link_weight(obs, link);
                            self.touched.push(link.0);
                        }
                        *slot
                    }
                    Position::At(_) => 1.0,
                };
                self.value.push((w * a * (a + 1.0) / 2.0, id));
            }
            for &l in &self.touched {
                self.link_weight[l as usize] = f64::NAN;
            }
            self.touched.clear();
            let order = |x: &(f64, u32), y: &(f64, u32)| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1));
            if rest < self.value.len() {
                self.value.select_nth_unstable_by(rest - 1, order);
            }
            self.value[..rest].sort_unstable_by(order);
            self.value[..rest].iter().for_each(|&(_, id)| grant(id));
        }
    }
}

/// α of a CV on `link`: its relative uncertainty times the CVs placed there (a CV at an
/// intersection has α = 1).
fn link_weight(obs: &Observation<'_>, link: crate::model::LinkId) -> f64 {
    let est = match obs.estimates {
        Some(all) => all[link.index()],
        None => obs.bs.estimate(obs.network, link),
    };
    let ft = obs.network.link(link).free_flow_s;
    (1.0 + est.travel_time_std_s / ft) * (1.0 + est.flow)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::GridSpec;
    use crate::model::rng::Rng;
    use crate::model::{BsView, IntersectionId, Network};
    use proptest::prelude::*;

    fn bs(net: &Network, vehicles: usize, seed: u64) -> BsView {
        // Table I's estimator and slot (every scenario default).
        let sc = crate::sim::Scenario::from_toml("name = \"t\"\n", std::path::Path::new("."));
        let mut bs = BsView::new(net, sc.unwrap().bs_config(seed));
        let m = net.num_intersections();
        for i in 0..vehicles {
            let o = IntersectionId::from_index(i % m);
            let d = IntersectionId::from_index((i + 1) % m);
            let v = bs.attach(o, d, 0);
            bs.report(v, place(net, v));
        }
        bs
    }

    /// Where CV `v` reports from: half of them crowd link 0 (a heavy weight), the others
    /// spread over the rest (light ones), so the value order alone would starve the light.
    fn place(net: &Network, v: VehicleId) -> Position {
        let i = v.index();
        let link = if i % 2 == 0 {
            0
        } else {
            1 + i % (net.num_links() - 1)
        };
        Position::On {
            link: crate::model::LinkId::from_index(link),
            offset_m: 1.0,
        }
    }

    /// Runs `slots` slots; returns the largest AoI any active CV had at any slot's start, and
    /// checks C1/C2 on the way.
    fn worst_aoi(
        sched: &mut AoiGuaranteed,
        net: &Network,
        bs: &mut BsView,
        rbs: usize,
        slots: u64,
        leave: &mut impl FnMut(u64) -> Option<usize>,
    ) -> u64 {
        let mut worst = 0;
        let mut grants = Vec::new();
        for t in 0..slots {
            if let Some(i) = leave(t) {
                let v = VehicleId::from_index(i % bs.vehicles().len());
                if bs.vehicle(v).active {
                    bs.detach(v);
                }
            }
            for (i, v) in bs.vehicles().iter().enumerate() {
                if v.active {
                    worst = worst.max(bs.aoi(VehicleId::from_index(i)));
                }
            }
            grants.clear();
            let obs = Observation {
                network: net,
                bs,
                rbs,
                decisions: &[],
                truth: None,
                estimates: None,
            };
            sched.schedule(&obs, &mut grants);
            assert!(grants.len() <= rbs);
            let mut seen = std::collections::HashSet::new();
            for (k, g) in grants.iter().enumerate() {
                assert_eq!(g.rb, RbId::from_index(k));
                assert!(seen.insert(g.vehicle), "one RB per CV");
                assert!(bs.vehicle(g.vehicle).active);
            }
            assert_eq!(grants.len(), rbs.min(bs.active_count()), "no RB left idle");
            for g in &grants {
                bs.report(g.vehicle, place(net, g.vehicle));
            }
            bs.advance();
        }
        worst
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

        /// Whenever the bound is feasible — at most N·(B + 1) CVs, all reported — no CV's AoI
        /// ever exceeds it, CVs leaving or not.
        #[test]
        fn no_cv_ever_exceeds_a_feasible_bound(
            rbs in 1usize..8, bound in 0u64..12, fill in 0.05f64..1.0, seed in any::<u64>(),
            leaves in any::<bool>(),
        ) {
            let net = Network::grid(GridSpec::default()).unwrap();
            let cap = rbs * (bound as usize + 1);
            let vehicles = ((cap as f64 * fill).ceil() as usize).clamp(1, cap);
            let mut b = bs(&net, vehicles, seed);
            b.advance();
            let mut rng = Rng::new(seed, 9);
            let mut leave = |_t: u64| (leaves && rng.below(10) == 0).then(|| rng.below(vehicles));
            let mut s = AoiGuaranteed::with_bound(bound);
            let worst = worst_aoi(&mut s, &net, &mut b, rbs, 300, &mut leave);
            prop_assert!(worst <= bound, "worst AoI {worst} > bound {bound} ({vehicles} CVs, {rbs} RBs)");
        }
    }

    #[test]
    fn the_default_bound_is_two_round_robin_cycles_and_holds() {
        let net = Network::grid(GridSpec::default()).unwrap();
        let s = AoiGuaranteed::default();
        assert_eq!(s.bound(40, 10), 7);
        assert_eq!(s.bound(41, 10), 9);
        assert_eq!(s.bound(1, 10), 1);
        let mut b = bs(&net, 40, 3);
        b.advance();
        let mut s = AoiGuaranteed::default();
        let worst = worst_aoi(&mut s, &net, &mut b, 10, 500, &mut |_| None);
        assert!(worst <= 7, "{worst}");
    }

    #[test]
    fn spare_rbs_go_to_old_reports_from_crowded_links_first_and_not_to_a_fresh_one() {
        let net = Network::grid(GridSpec::default()).unwrap();
        let mut b = bs(&net, 4, 1);
        for _ in 0..3 {
            b.advance();
        }
        // CV 2 reported just now, the others 3 slots ago; bound 100: nothing is urgent.
        b.report(VehicleId(2), place(&net, VehicleId(2)));
        b.advance();
        let obs = Observation {
            network: &net,
            bs: &b,
            rbs: 3,
            decisions: &[],
            truth: None,
            estimates: None,
        };
        let mut out = Vec::new();
        AoiGuaranteed::with_bound(100).schedule(&obs, &mut out);
        let got: Vec<u32> = out.iter().map(|g| g.vehicle.0).collect();
        // CV 0 shares link 0 with CV 2 (F̂ = 2): the heaviest; CV 2's report is fresh (index 0).
        assert_eq!(got[0], 0, "{got:?}");
        let mut rest = got[1..].to_vec();
        rest.sort();
        assert_eq!(rest, vec![1, 3], "{got:?}");
    }
}
