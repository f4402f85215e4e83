//! Routers that need no training.
//!
//! - `shortest-free-flow`: static shortest path by free-flow time (ignores the BS's estimates).
//! - `travel-time`: Dijkstra on the BS's T̂, re-planned at every intersection (the paper's
//!   travel-time-only baseline, analytic form).
//! - `aoi-aware`: Dijkstra on `T̂_l · (1 + λ · A_l·slot_s / ft_l)`, with A_l the link AoI the BS
//!   sees (eq. 2: Σ of the ages of the CVs it places on l). The penalty is dimensionless — the
//!   summed unseen time of the link's CVs relative to the link's free-flow time — so it is zero
//!   on fresh or empty links, grows linearly with link AoI, and is comparable across link lengths.
//!   λ is `policy.aoi_penalty` in the scenario.
//! - `oracle`: Dijkstra on the true T_l, the full-information reference (simulator only).
//!
//! Each prices turns if the scenario's `policy.turn_penalty_s` is above 0 (off by default,
//! `crate::model::routing::TurnPenalty`): not in the paper, whose routes are shortest paths on
//! link costs alone.

use super::{NextHop, Observation, PolicyError, Router};
use crate::model::routing::{best_next_link, DistCache, FreeFlowRoutes, TurnPenalty};
use crate::model::{LinkEstimate, Network};

/// Static shortest free-flow path.
#[derive(Clone, Debug)]
pub struct ShortestFreeFlow {
    routes: FreeFlowRoutes,
}

impl ShortestFreeFlow {
    /// Shortest free-flow paths paying `penalty` for each turn (`TurnPenalty::default()`:
    /// none).
    pub fn with_penalty(network: &Network, penalty: TurnPenalty) -> Self {
        ShortestFreeFlow {
            routes: FreeFlowRoutes::with_penalty(network, penalty),
        }
    }
}

impl Router for ShortestFreeFlow {
    fn name(&self) -> &'static str {
        "shortest-free-flow"
    }
    fn route(&mut self, obs: &Observation<'_>, out: &mut Vec<NextHop>) -> Result<(), PolicyError> {
        for d in obs.decisions {
            let to = self.routes.to(d.destination);
            if let Some(l) = best_next_link(obs.network, d.at, d.came, &self.routes.cost, to) {
                out.push(NextHop {
                    vehicle: d.vehicle,
                    next: obs.network.link(l).to,
                });
            }
        }
        Ok(())
    }
}

/// The `aoi-aware` cost of a link with estimate `e` and free-flow time `free_flow_s`:
/// `T̂ · (1 + λ · A·slot_s / ft)` (module docs). Shared with the `residual-aoi-aware` decoding,
/// whose zero output must route exactly like this router.
pub fn aoi_aware_cost(e: &LinkEstimate, free_flow_s: f64, lambda: f64, slot_s: f64) -> f64 {
    e.travel_time_s * (1.0 + lambda * e.aoi_sum_slots * slot_s / free_flow_s)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum CostKind {
    Estimate,
    AoiAware(f64),
    Truth,
}

/// Dijkstra re-planned at each intersection on a per-slot link cost.
#[derive(Clone, Debug)]
pub struct Dijkstra {
    kind: CostKind,
    estimates: Vec<LinkEstimate>,
    cost: Vec<f64>,
    /// Cost-to-destination per destination within one slot.
    dist: DistCache,
}

impl Dijkstra {
    fn with(kind: CostKind) -> Self {
        Dijkstra {
            kind,
            estimates: Vec::new(),
            cost: Vec::new(),
            dist: DistCache::default(),
        }
    }
    /// The same router paying `penalty` for each turn.
    pub fn with_turn_penalty(self, penalty: TurnPenalty) -> Self {
        Dijkstra {
            dist: DistCache::with_penalty(penalty),
            ..self
        }
    }
    /// Dijkstra on T̂.
    pub fn travel_time() -> Self {
        Self::with(CostKind::Estimate)
    }
    /// Dijkstra on T̂ with the AoI penalty λ.
    pub fn aoi_aware(lambda: f64) -> Self {
        Self::with(CostKind::AoiAware(lambda))
    }
    /// Dijkstra on the true travel times.
    pub fn oracle() -> Self {
        Self::with(CostKind::Truth)
    }

    /// The slot's estimates: the observation's, else computed into `buf`.
    fn estimates<'s, 'b: 's>(
        obs: &Observation<'b>,
        buf: &'s mut Vec<LinkEstimate>,
    ) -> &'s [LinkEstimate] {
        match obs.estimates {
            Some(e) => e,
            None => {
                obs.bs.estimate_all(obs.network, buf);
                buf
            }
        }
    }

    fn fill_costs(&mut self, obs: &Observation<'_>) -> Result<(), PolicyError> {
        let net = obs.network;
        self.cost.clear();
        match self.kind {
            CostKind::Truth => {
                let truth = obs
                    .truth
                    .ok_or_else(|| PolicyError::NeedsTruth("oracle".into()))?;
                self.cost.extend_from_slice(truth.link_travel_time_s);
            }
            CostKind::Estimate => {
                let est = Self::estimates(obs, &mut self.estimates);
                self.cost.extend(est.iter().map(|e| e.travel_time_s));
            }
            CostKind::AoiAware(lambda) => {
                let est = Self::estimates(obs, &mut self.estimates);
                let slot_s = obs.bs.config().slot_s;
                self.cost.extend(
                    est.iter()
                        .zip(net.links())
                        .map(|(e, l)| aoi_aware_cost(e, l.free_flow_s, lambda, slot_s)),
                );
            }
        }
        Ok(())
    }
}

impl Router for Dijkstra {
    fn name(&self) -> &'static str {
        match self.kind {
            CostKind::Estimate => "travel-time",
            CostKind::AoiAware(_) => "aoi-aware",
            CostKind::Truth => "oracle",
        }
    }
    fn needs_truth(&self) -> bool {
        self.kind == CostKind::Truth
    }
    fn route(&mut self, obs: &Observation<'_>, out: &mut Vec<NextHop>) -> Result<(), PolicyError> {
        self.fill_costs(obs)?;
        let net = obs.network;
        self.dist.reset();
        for d in obs.decisions {
            let to = self.dist.to_dest(net, d.destination, &self.cost);
            if let Some(l) = best_next_link(net, d.at, d.came, &self.cost, to) {
                out.push(NextHop {
                    vehicle: d.vehicle,
                    next: net.link(l).to,
                });
            }
        }
        Ok(())
    }
}
