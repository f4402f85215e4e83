//! A policy with one of its two decisions handed to an analytic component.
//!
//! A learned policy makes two decisions at once: each waiting CV's next hop and the slot's RB
//! grants. When it routes worse than a baseline, the two heads cannot be told apart from the
//! outside — a poor RB schedule makes the BS's estimates noisier (σ_l = |∂T̂/∂Ĉ|·κ·Ā_l), which
//! slows every CV routed on them. [`Ablation`] runs the inner policy as usual and then replaces
//! its next hops with an analytic [`Router`]'s, or its grants with an analytic [`Scheduler`]'s
//! (or both), on the same [`Observation`]. `agdrp evaluate --router / --scheduler` builds one.

use super::{Action, Observation, Policy, PolicyError, Router, Scheduler};

/// `inner` with its routing and/or its RB scheduling replaced.
pub struct Ablation {
    inner: Box<dyn Policy>,
    router: Option<Box<dyn Router>>,
    scheduler: Option<Box<dyn Scheduler>>,
    scratch: Action,
}

impl Ablation {
    /// `None` keeps the inner policy's own decision.
    pub fn new(
        inner: Box<dyn Policy>,
        router: Option<Box<dyn Router>>,
        scheduler: Option<Box<dyn Scheduler>>,
    ) -> Self {
        Ablation {
            inner,
            router,
            scheduler,
            scratch: Action::default(),
        }
    }
}

impl Policy for Ablation {
    /// `INNER (routes: R)`, `INNER (RBs: S)` or `INNER (routes: R, RBs: S)`.
    fn name(&self) -> String {
        let mut parts = Vec::new();
        if let Some(r) = &self.router {
            parts.push(format!("routes: {}", r.name()));
        }
        if let Some(s) = &self.scheduler {
            parts.push(format!("RBs: {}", s.name()));
        }
        if parts.is_empty() {
            return self.inner.name();
        }
        format!("{} ({})", self.inner.name(), parts.join(", "))
    }
    fn needs_truth(&self) -> bool {
        self.inner.needs_truth() || self.router.as_ref().is_some_and(|r| r.needs_truth())
    }
    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
        if let Some(s) = &mut self.scheduler {
            s.reset(seed);
        }
    }
    fn act_into(&mut self, obs: &Observation<'_>, action: &mut Action) -> Result<(), PolicyError> {
        // The inner policy still decides both every slot, so any state it keeps across slots
        // stays in step with the observations; only what reaches the world is replaced.
        self.inner.act_into(obs, &mut self.scratch)?;
        action.clear();
        match &mut self.router {
            Some(r) if !obs.decisions.is_empty() => r.route(obs, &mut action.next_hops)?,
            Some(_) => {}
            None => action.next_hops.extend_from_slice(&self.scratch.next_hops),
        }
        match &mut self.scheduler {
            Some(s) => s.schedule(obs, &mut action.grants),
            None => action.grants.extend_from_slice(&self.scratch.grants),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{analytic, router_by_name, scheduler_by_name, RouterParams};
    use crate::sim::{run_episode, Environment};

    fn env() -> Environment {
        let toml = include_str!("../../scenarios/tiny.toml");
        let sc = crate::sim::Scenario::from_toml(toml, std::path::Path::new(".")).unwrap();
        Environment::new(sc).unwrap()
    }

    fn composite(env: &Environment, router: &str, scheduler: &str) -> Box<dyn Policy> {
        let p = RouterParams::default();
        Box::new(analytic(router, scheduler, env.network(), p, 7).unwrap())
    }

    #[test]
    fn replacing_both_decisions_runs_exactly_the_replacement() {
        let mut e = env();
        let p = RouterParams::default();
        let mut ablated = Ablation::new(
            composite(&e, "shortest-free-flow", "random"),
            Some(router_by_name("travel-time", e.network(), p).unwrap()),
            Some(scheduler_by_name("round-robin", 7).unwrap()),
        );
        let mut reference = composite(&e, "travel-time", "round-robin");
        let a = run_episode(&mut e, &mut ablated, 3).unwrap();
        let b = run_episode(&mut e, reference.as_mut(), 3).unwrap();
        assert_eq!(a.metrics, b.metrics);
        assert_eq!(
            ablated.name(),
            "shortest-free-flow+random (routes: travel-time, RBs: round-robin)"
        );
    }

    #[test]
    fn replacing_the_scheduler_keeps_the_inner_routes() {
        let mut e = env();
        let mut ablated = Ablation::new(
            composite(&e, "travel-time", "random"),
            None,
            Some(scheduler_by_name("max-age-first", 7).unwrap()),
        );
        let mut reference = composite(&e, "travel-time", "max-age-first");
        let a = run_episode(&mut e, &mut ablated, 5).unwrap();
        let b = run_episode(&mut e, reference.as_mut(), 5).unwrap();
        assert_eq!(a.metrics, b.metrics);
        assert_eq!(ablated.name(), "travel-time+random (RBs: max-age-first)");
    }

    #[test]
    fn an_oracle_router_makes_the_ablation_need_the_truth() {
        let e = env();
        let p = RouterParams::default();
        let ablated = Ablation::new(
            composite(&e, "travel-time", "round-robin"),
            Some(router_by_name("oracle", e.network(), p).unwrap()),
            None,
        );
        assert!(ablated.needs_truth());
        let plain = Ablation::new(composite(&e, "travel-time", "round-robin"), None, None);
        assert!(!plain.needs_truth());
        assert_eq!(plain.name(), "travel-time+round-robin");
    }
}
