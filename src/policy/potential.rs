//! The potential Φ behind the per-vehicle progress term of training (docs/TRAINING.md).
//!
//! Each CV's reward carries `k·(Φ(s) − Φ(s'))`, Φ = its remaining travel time to its
//! destination as the BS can estimate it, over the time scale τ_T. γ = 0.9 over 100 ms slots
//! is a ~1 s horizon, so without this term a next hop is credited for nothing it causes: the
//! term moves at the decision itself. Two estimates of the remaining time:
//! - [`ProgressPotential::FreeFlow`]: the dead-reckoned free-flow time to the decision point
//!   plus the shortest free-flow time from there (feature 3 of the per-vehicle encoding). Blind
//!   to congestion: it teaches the static shortest path, which on `congested` jams (the
//!   `shortest-free-flow` router is the one analytic router that strands CVs there).
//! - [`ProgressPotential::Estimated`]: the same on the BS's T̂ — the time to the decision point
//!   scaled by T̂/ft of the link it is on, plus Dijkstra on T̂ from there. A next hop onto a
//!   congested link then costs at once what the `travel-time` router would charge it, and the
//!   actor is left to learn where T̂ misleads (stale estimates) and when RBs pay off.
//!   The trainer values s and s′ of a transition on the same slot's estimates, so the term is
//!   what the CV's own slot did. Measured worse than free-flow (docs/RESULTS.md): on
//!   `congested` T̂ is stale and heavy-tailed, and the actor learns to chase it.
//!
//! Summed over a trip the term telescopes to Φ at the start (the same for every route), so
//! it shapes when the cost of a detour is felt, not which trip is cheapest in total.

use super::encoding::{feature, Encoder};
use super::Observation;
use crate::model::routing::{free_flow_table, Dijkstra};
use crate::model::{IntersectionId, LinkEstimate, Network, VehicleId};
use serde::{Deserialize, Serialize};

/// Which remaining-time estimate the progress term uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProgressPotential {
    /// Free-flow remaining time (what runs written before the choice existed used).
    #[default]
    FreeFlow,
    /// Remaining time on the BS's link estimates T̂.
    Estimated,
}

impl ProgressPotential {
    /// The CLI and file name.
    pub fn name(self) -> &'static str {
        match self {
            ProgressPotential::FreeFlow => "free-flow",
            ProgressPotential::Estimated => "estimated",
        }
    }
}

impl std::str::FromStr for ProgressPotential {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "free-flow" => Ok(ProgressPotential::FreeFlow),
            "estimated" => Ok(ProgressPotential::Estimated),
            _ => Err(format!(
                "unknown progress potential {s:?} (expected free-flow or estimated)"
            )),
        }
    }
}

/// Computes Φ per CV; [`Potential::refresh`] once per slot, then [`Potential::phi`] per CV.
#[derive(Clone, Debug)]
pub struct Potential {
    kind: ProgressPotential,
    time_scale_s: f64,
    m: usize,
    ff_to: Vec<f64>,
    /// T̂ per link (estimated kind).
    cost: Vec<f64>,
    /// T̂/ft per link (estimated kind).
    ratio: Vec<f64>,
    sp: Dijkstra,
    /// Cost-to-destination under `cost`, `dist[dest·M + from]`, filled per destination on
    /// first use within a slot.
    dist: Vec<f64>,
    have: Vec<bool>,
}

impl Potential {
    /// `time_scale_s`: τ_T, the same normaliser as the encoding's.
    pub fn new(network: &Network, kind: ProgressPotential, time_scale_s: f64) -> Self {
        let m = network.num_intersections();
        Potential {
            kind,
            time_scale_s,
            m,
            ff_to: free_flow_table(network),
            cost: Vec::new(),
            ratio: Vec::new(),
            sp: Dijkstra::default(),
            dist: vec![f64::INFINITY; m * m],
            have: vec![false; m],
        }
    }

    pub fn kind(&self) -> ProgressPotential {
        self.kind
    }

    /// Whether [`Potential::phi`] can be called: the free-flow kind always, the estimated
    /// kind after its first [`Potential::refresh`].
    pub fn is_ready(&self) -> bool {
        self.kind == ProgressPotential::FreeFlow || !self.cost.is_empty()
    }

    /// Takes this slot's link estimates (ignored by the free-flow kind).
    pub fn refresh(&mut self, network: &Network, estimates: &[LinkEstimate]) {
        if self.kind == ProgressPotential::FreeFlow {
            return;
        }
        assert_eq!(
            estimates.len(),
            network.num_links(),
            "one estimate per link"
        );
        self.cost.clear();
        self.cost
            .extend(estimates.iter().map(|e| e.travel_time_s.max(0.0)));
        self.ratio.clear();
        self.ratio.extend(
            self.cost
                .iter()
                .zip(network.links())
                .map(|(t, l)| t / l.free_flow_s),
        );
        self.have.fill(false);
    }

    fn remaining_from(&mut self, net: &Network, from: IntersectionId, dest: IntersectionId) -> f64 {
        let (d, f) = (dest.index(), from.index());
        match self.kind {
            ProgressPotential::FreeFlow => self.ff_to[d * self.m + f],
            ProgressPotential::Estimated => {
                if !self.have[d] {
                    let dist = self.sp.costs_to(net, dest, &self.cost);
                    self.dist[d * self.m..(d + 1) * self.m].copy_from_slice(dist);
                    self.have[d] = true;
                }
                self.dist[d * self.m + f]
            }
        }
    }

    /// Φ of `v` (waiting at `waiting_at`, if it is): its remaining time / τ_T, clipped like
    /// every feature. For the free-flow kind this is exactly feature 3 of the encoding.
    pub fn phi(
        &mut self,
        obs: &Observation<'_>,
        v: VehicleId,
        waiting_at: Option<IntersectionId>,
    ) -> f32 {
        let (point, to_point_s, link) = Encoder::decision_point(obs, v, waiting_at);
        let dest = obs.bs.vehicle(v).destination;
        let to_point = match (self.kind, link) {
            (ProgressPotential::Estimated, Some(l)) => to_point_s * self.ratio[l.index()],
            _ => to_point_s,
        };
        let rest = self.remaining_from(obs.network, point, dest);
        feature((to_point + rest) / self.time_scale_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::encoding::{active_rows, PER_VEHICLE_OBS_DIM};
    use crate::policy::{Action, NextHop, Policy};
    use crate::sim::{Environment, Scenario};

    fn env(toml: &str) -> Environment {
        Environment::new(Scenario::from_toml(toml, std::path::Path::new(".")).unwrap()).unwrap()
    }

    /// Runs `slots` slots of travel-time + round-robin and calls `check` on every slot.
    fn run(e: &mut Environment, slots: usize, mut check: impl FnMut(&Environment)) {
        let net = e.network().clone();
        let mut p = crate::policy::analytic(
            "travel-time",
            "round-robin",
            &net,
            crate::policy::RouterParams::default(),
            1,
        )
        .unwrap();
        let mut a = Action::default();
        for _ in 0..slots {
            check(e);
            p.act_into(&e.observation(), &mut a).unwrap();
            e.step(&a).unwrap();
        }
    }

    #[test]
    fn the_free_flow_potential_is_feature_three_of_the_encoding() {
        let mut e = env("name = \"e\"");
        let net = e.network().clone();
        let ts = net.mean_free_flow_s();
        let mut enc = Encoder::new(
            &net,
            crate::sim::RewardScales {
                time_s: ts,
                aoi_slots: 4.0,
            },
        );
        let mut pot = Potential::new(&net, ProgressPotential::FreeFlow, ts);
        let mut f = [0f32; PER_VEHICLE_OBS_DIM];
        run(&mut e, 300, |e| {
            let obs = e.observation();
            enc.refresh(&obs);
            pot.refresh(&net, enc.estimates());
            let (rows, waiting) = active_rows(&obs);
            for (v, w) in rows.iter().zip(&waiting) {
                enc.per_vehicle(&obs, *v, *w, &mut f);
                assert_eq!(pot.phi(&obs, *v, *w), f[3], "CV {v:?}");
            }
        });
    }

    #[test]
    fn the_estimated_potential_is_never_below_the_free_flow_one() {
        // T̂ = ft·(1 + α(F̂/Ĉ)^β) ≥ ft, so on T̂ the remaining time can only be longer.
        let mut e = env("name = \"e\"\n[fleet]\nvehicles = 120\n[radio]\nrbs = 2\n");
        let net = e.network().clone();
        let ts = net.mean_free_flow_s();
        let mut enc = Encoder::new(
            &net,
            crate::sim::RewardScales {
                time_s: ts,
                aoi_slots: 60.0,
            },
        );
        let mut ff = Potential::new(&net, ProgressPotential::FreeFlow, ts);
        let mut est = Potential::new(&net, ProgressPotential::Estimated, ts);
        let mut longer = 0;
        run(&mut e, 300, |e| {
            let obs = e.observation();
            enc.refresh(&obs);
            ff.refresh(&net, enc.estimates());
            est.refresh(&net, enc.estimates());
            let (rows, waiting) = active_rows(&obs);
            for (v, w) in rows.iter().zip(&waiting) {
                let (a, b) = (ff.phi(&obs, *v, *w), est.phi(&obs, *v, *w));
                assert!(b >= a - 1e-5, "CV {v:?}: estimated {b} < free-flow {a}");
                longer += (b > a + 1e-3) as usize;
            }
        });
        assert!(longer > 0, "the fleet's own flow never lengthened T̂");
    }

    #[test]
    fn under_the_estimated_potential_a_hop_costs_its_t_hat_plus_the_t_hat_shortest_rest() {
        let toml = "name = \"e\"\n[fleet]\nvehicles = 120\n[radio]\nrbs = 2\n";
        let e0 = env(toml);
        let net = e0.network().clone();
        let ts = net.mean_free_flow_s();
        let obs = e0.observation();
        let d = obs.decisions[0];
        let mut enc = Encoder::new(
            &net,
            crate::sim::RewardScales {
                time_s: ts,
                aoi_slots: 60.0,
            },
        );
        let mut est = Potential::new(&net, ProgressPotential::Estimated, ts);
        // Every hop out of the CV's intersection, one (same-seed) environment each: the CV alone is told
        // where to go and nobody reports, so the next slot's estimates are the same for all.
        let mut after = Vec::new();
        for &l in net.outgoing(d.at) {
            let mut e = env(toml);
            let next = net.link(l).to;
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
            est.refresh(&net, enc.estimates());
            let t_hat: Vec<f64> = enc.estimates().iter().map(|x| x.travel_time_s).collect();
            let rest =
                crate::model::routing::Dijkstra::default().costs_to(&net, d.destination, &t_hat)
                    [next.index()];
            let want = ((t_hat[l.index()] + rest) / ts) as f32;
            let got = est.phi(&obs, d.vehicle, None);
            assert!(
                (got - want).abs() < 1e-4,
                "hop to {next:?}: Φ {got} vs {want}"
            );
            after.push(got);
        }
        // Before the hop Φ is the best of them, so the progress term Φ(s) − Φ(s') is ~0 for
        // the travel-time router's choice and negative for every other.
        enc.refresh(&obs);
        est.refresh(&net, enc.estimates());
        let before = est.phi(&obs, d.vehicle, Some(d.at));
        let best = after.iter().copied().fold(f32::INFINITY, f32::min);
        assert!((before - best).abs() < 1e-4, "{before} vs best hop {best}");
    }

    #[test]
    fn potential_names_round_trip_and_unknown_ones_are_named() {
        for p in [ProgressPotential::FreeFlow, ProgressPotential::Estimated] {
            assert_eq!(p.name().parse::<ProgressPotential>(), Ok(p));
        }
        let err = "shortest".parse::<ProgressPotential>().unwrap_err();
        assert!(
            err.contains("\"shortest\"") && err.contains("estimated"),
            "{err}"
        );
    }
}
