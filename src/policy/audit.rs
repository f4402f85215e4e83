//! Where a router departs from Dijkstra on the BS's estimates, and whether that was right.
//!
//! A learned router with the `residual` decoding is a correction to the `travel-time` router
//! (Dijkstra on T̂); when it routes worse than that router, the question is whether its
//! departures from it carry information. [`RouteAudit`] runs the inner policy unchanged and, for
//! every next hop it gives, asks the `travel-time` router the same question on the same
//! observation. Where the two differ (a *deviation*) it values both hops on the simulator's true
//! link times — the true time of the link plus the true shortest time from its end to the
//! destination, the `oracle` router's cost — and counts whether the chosen hop was truly cheaper.
//! The true cost is a snapshot of the slot's truth (what the `oracle` acts on), not the time the
//! CV then took. `agdrp evaluate --route-audit` builds one; it needs the simulator's truth.

use super::{Action, NextHop, Observation, Policy, PolicyError, Router};
use crate::model::routing::DistCache;
use serde::Serialize;
use std::sync::{Arc, Mutex};

/// Counts over the decisions an audit saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct AuditCounts {
    /// Next hops the inner policy gave.
    pub decisions: u64,
    /// Of those, hops other than Dijkstra on T̂'s.
    pub deviations: u64,
    /// Deviations to a hop with a truly lower cost to the destination.
    pub truly_cheaper: u64,
    /// Deviations to a hop with a truly higher cost.
    pub truly_dearer: u64,
    /// Σ ln(true cost of the chosen hop / true cost of Dijkstra on T̂'s hop) over deviations.
    pub sum_true_log_ratio: f64,
}

impl AuditCounts {
    /// The counts of two runs together.
    pub fn add(&mut self, o: &AuditCounts) {
        self.decisions += o.decisions;
        self.deviations += o.deviations;
        self.truly_cheaper += o.truly_cheaper;
        self.truly_dearer += o.truly_dearer;
        self.sum_true_log_ratio += o.sum_true_log_ratio;
    }

    /// Counts and rates as reported: `deviation_rate` (of decisions), `truly_cheaper_share` and
    /// `truly_dearer_share` (of deviations; the rest were exact ties, common on empty links of
    /// equal length), `mean_true_log_ratio` (over deviations; > 0: the departures cost time).
    pub fn report(&self) -> serde_json::Value {
        let ratio = |a: f64, b: u64| if b > 0 { a / b as f64 } else { f64::NAN };
        let mut v = serde_json::to_value(self).expect("plain counts serialise");
        v["deviation_rate"] = ratio(self.deviations as f64, self.decisions).into();
        v["truly_cheaper_share"] = ratio(self.truly_cheaper as f64, self.deviations).into();
        v["truly_dearer_share"] = ratio(self.truly_dearer as f64, self.deviations).into();
        v["mean_true_log_ratio"] = ratio(self.sum_true_log_ratio, self.deviations).into();
        v
    }
}

/// Where an audit's counts are read from outside while the policy itself is boxed away.
#[derive(Clone, Debug)]
pub struct AuditHandle {
    counts: Arc<Mutex<AuditCounts>>,
    /// The reference router's name (what the deviations are measured from).
    pub reference: &'static str,
}

impl AuditHandle {
    /// The counts since the last call (an episode's, when called after each), reset to zero.
    pub fn take(&self) -> AuditCounts {
        std::mem::take(&mut *self.counts.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

/// `inner`, unchanged, with its next hops audited against `reference` (Dijkstra on T̂).
pub struct RouteAudit {
    inner: Box<dyn Policy>,
    reference: Box<dyn Router>,
    refs: Vec<NextHop>,
    true_dist: DistCache,
    counts: Arc<Mutex<AuditCounts>>,
}

impl RouteAudit {
    /// `reference` is the router deviations are measured from (`travel-time`).
    pub fn new(inner: Box<dyn Policy>, reference: Box<dyn Router>) -> (Self, AuditHandle) {
        let handle = AuditHandle {
            counts: Arc::default(),
            reference: reference.name(),
        };
        let audit = RouteAudit {
            inner,
            reference,
            refs: Vec::new(),
            true_dist: DistCache::default(),
            counts: handle.counts.clone(),
        };
        (audit, handle)
    }
}

impl Policy for RouteAudit {
    /// The inner policy's: an audit does not change what it does.
    fn name(&self) -> String {
        self.inner.name()
    }
    fn needs_truth(&self) -> bool {
        true
    }
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
    }
    fn act_into(&mut self, obs: &Observation<'_>, action: &mut Action) -> Result<(), PolicyError> {
        self.inner.act_into(obs, action)?;
        if action.next_hops.is_empty() {
            return Ok(());
        }
        let truth = obs
            .truth
            .ok_or_else(|| PolicyError::NeedsTruth("route audit".into()))?;
        self.refs.clear();
        self.reference.route(obs, &mut self.refs)?;
        self.true_dist.reset();
        let net = obs.network;
        let t = truth.link_travel_time_s;
        let mut counts = self.counts.lock().unwrap_or_else(|e| e.into_inner());
        for hop in &action.next_hops {
            let Some(d) = obs.decisions.iter().find(|d| d.vehicle == hop.vehicle) else {
                continue;
            };
            let Some(r) = self.refs.iter().find(|r| r.vehicle == hop.vehicle) else {
                continue;
            };
            counts.decisions += 1;
            if r.next == hop.next {
                continue;
            }
            counts.deviations += 1;
            let dist = self.true_dist.to(net, d.destination, t);
            let cost = |next| {
                net.link_between(d.at, next)
                    .map_or(f64::NAN, |l| t[l.index()] + dist[next.index()])
            };
            let ratio = (cost(hop.next) / cost(r.next)).ln();
            if ratio < 0.0 {
                counts.truly_cheaper += 1;
            } else if ratio > 0.0 {
                counts.truly_dearer += 1;
            }
            if ratio.is_finite() {
                counts.sum_true_log_ratio += ratio;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{analytic, router_by_name, RouterParams};
    use crate::sim::{run_episode, Environment, Scenario};

    fn env() -> Environment {
        let toml = include_str!("../../scenarios/congested.toml");
        let mut sc = Scenario::from_toml(toml, std::path::Path::new("scenarios")).unwrap();
        sc.fleet.vehicles = 40;
        Environment::new(sc).unwrap()
    }

    fn audited(e: &Environment, router: &str) -> (RouteAudit, AuditHandle) {
        let p = RouterParams::default();
        let inner = Box::new(analytic(router, "round-robin", e.network(), p, 7).unwrap());
        RouteAudit::new(
            inner,
            router_by_name("travel-time", e.network(), p).unwrap(),
        )
    }

    /// The audit of one episode of `router` against Dijkstra on T̂.
    fn counts_of(router: &str) -> AuditCounts {
        let mut e = env();
        let (mut a, handle) = audited(&e, router);
        run_episode(&mut e, &mut a, 3).unwrap();
        handle.take()
    }

    #[test]
    fn the_reference_router_audited_against_itself_never_deviates_and_runs_as_without_the_audit() {
        let mut e = env();
        let (mut a, handle) = audited(&e, "travel-time");
        assert_eq!(handle.reference, "travel-time");
        let with = run_episode(&mut e, &mut a, 3).unwrap();
        let p = RouterParams::default();
        let mut plain = analytic("travel-time", "round-robin", e.network(), p, 7).unwrap();
        let without = run_episode(&mut e, &mut plain, 3).unwrap();
        assert_eq!(with.metrics, without.metrics);
        let c = handle.take();
        assert_eq!(handle.take(), AuditCounts::default(), "taking resets");
        assert!(c.decisions > 0, "{c:?}");
        assert_eq!((c.deviations, c.sum_true_log_ratio), (0, 0.0));
        assert!(
            c.report()["truly_cheaper_share"].is_null(),
            "NaN reports as null"
        );
    }

    #[test]
    fn the_oracle_deviates_only_to_hops_that_are_truly_no_dearer() {
        let c = counts_of("oracle");
        assert!(
            c.deviations > 0,
            "the estimates are stale on congested: {c:?}"
        );
        assert_eq!(c.truly_dearer, 0, "{c:?}");
        assert!(c.sum_true_log_ratio <= 0.0, "{c:?}");
    }

    #[test]
    fn a_free_flow_router_is_caught_taking_truly_dearer_hops() {
        let c = counts_of("shortest-free-flow");
        assert!(
            c.deviations > 0 && c.truly_dearer > c.truly_cheaper,
            "{c:?}"
        );
        let r = c.report();
        assert_eq!(r["decisions"], c.decisions);
        assert!(r["mean_true_log_ratio"].as_f64().unwrap() > 0.0, "{r}");
    }
}
