//! The one decision interface shared by the simulator and the server.
//!
//! Both build an [`Observation`] — what the BS knows at a slot, never the truth (the `oracle`
//! reference router is the one exception, and only the simulator can feed it) — and call a
//! [`Policy`], which answers an [`Action`]: a next intersection for each CV waiting at an
//! intersection, and RB grants for the slot. Analytic policies are a [`Router`] combined with a
//! [`Scheduler`] ([`Composite`]); learned policies implement [`Policy`] directly.

pub mod ablation;
pub mod audit;
pub mod decode;
pub mod encoding;
pub mod guaranteed;
pub mod potential;
pub mod routers;
pub mod schedulers;
pub mod slots;

use crate::model::{BsView, Grant, IntersectionId, LinkEstimate, LinkId, Network, VehicleId};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A CV standing at an intersection that needs its next hop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Decision {
    pub vehicle: VehicleId,
    pub at: IntersectionId,
    pub destination: IntersectionId,
    /// The link it arrived on; `None` at its origin. On a network with banned turns it says
    /// which out-links it may take ([`Network::next_links`]).
    #[serde(default)]
    pub came: Option<LinkId>,
}

/// "Go from your intersection to `next`" (must be adjacent).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NextHop {
    pub vehicle: VehicleId,
    pub next: IntersectionId,
}

/// A policy's answer for one slot. Buffers are reused across slots by [`Policy::act_into`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Action {
    pub next_hops: Vec<NextHop>,
    pub grants: Vec<Grant>,
}

impl Action {
    pub fn clear(&mut self) {
        self.next_hops.clear();
        self.grants.clear();
    }
}

/// The true link state, for the `oracle` reference only (the simulator can provide it; the
/// server never does).
#[derive(Clone, Copy, Debug)]
pub struct Truth<'a> {
    /// True BPR travel time of each link for the nominal vehicle (seconds).
    pub link_travel_time_s: &'a [f64],
}

/// What the BS knows at one slot.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    pub network: &'a Network,
    pub bs: &'a BsView,
    /// RBs available this slot (N).
    pub rbs: usize,
    /// CVs waiting at an intersection for a next hop.
    pub decisions: &'a [Decision],
    pub truth: Option<Truth<'a>>,
    /// `bs.estimate_all` for this slot, when the caller already has it (the server computes
    /// it once per slot); None: a policy that needs it computes it.
    pub estimates: Option<&'a [LinkEstimate]>,
}

impl Observation<'_> {
    /// Current slot t.
    pub fn slot(&self) -> u64 {
        self.bs.slot()
    }
}

/// Why a policy could not act.
#[derive(Debug, Error, PartialEq)]
pub enum PolicyError {
    #[error("policy {0} needs the true link state, which only the simulator provides")]
    NeedsTruth(String),
    #[error("policy {policy} failed: {reason}")]
    Failed { policy: String, reason: String },
}

/// Anything that decides next hops and RB grants.
pub trait Policy: Send {
    /// A short, stable name (reported in metrics and summaries).
    fn name(&self) -> String;
    /// Whether the policy reads [`Observation::truth`].
    fn needs_truth(&self) -> bool {
        false
    }
    /// Called at the start of an episode.
    fn reset(&mut self, _seed: u64) {}
    /// Writes the action for `obs` into `action` (cleared first), reusing its buffers.
    fn act_into(&mut self, obs: &Observation<'_>, action: &mut Action) -> Result<(), PolicyError>;
    /// Convenience form of [`Policy::act_into`].
    fn act(&mut self, obs: &Observation<'_>) -> Result<Action, PolicyError> {
        let mut a = Action::default();
        self.act_into(obs, &mut a)?;
        Ok(a)
    }
}

/// Picks next hops for the waiting CVs.
pub trait Router: Send {
    fn name(&self) -> &'static str;
    fn needs_truth(&self) -> bool {
        false
    }
    fn route(&mut self, obs: &Observation<'_>, out: &mut Vec<NextHop>) -> Result<(), PolicyError>;
}

/// Grants RBs for the slot (must satisfy C1/C2).
pub trait Scheduler: Send {
    fn name(&self) -> &'static str;
    fn reset(&mut self, _seed: u64) {}
    fn schedule(&mut self, obs: &Observation<'_>, out: &mut Vec<Grant>);
}

/// An analytic policy: any router with any scheduler.
pub struct Composite {
    pub router: Box<dyn Router>,
    pub scheduler: Box<dyn Scheduler>,
}

impl Policy for Composite {
    fn name(&self) -> String {
        format!("{}+{}", self.router.name(), self.scheduler.name())
    }
    fn needs_truth(&self) -> bool {
        self.router.needs_truth()
    }
    fn reset(&mut self, seed: u64) {
        self.scheduler.reset(seed);
    }
    fn act_into(&mut self, obs: &Observation<'_>, action: &mut Action) -> Result<(), PolicyError> {
        action.clear();
        if !obs.decisions.is_empty() {
            self.router.route(obs, &mut action.next_hops)?;
        }
        self.scheduler.schedule(obs, &mut action.grants);
        Ok(())
    }
}

/// Names of the analytic routers, in table order.
pub const ROUTERS: [&str; 4] = ["shortest-free-flow", "travel-time", "aoi-aware", "oracle"];
/// Names of the schedulers, in table order.
pub const SCHEDULERS: [&str; 4] = ["round-robin", "max-age-first", "random", "aoi-guaranteed"];

/// An unknown policy name.
#[derive(Debug, Error, PartialEq)]
#[error("unknown {kind} {name:?} (known: {known})")]
pub struct UnknownName {
    pub kind: &'static str,
    pub name: String,
    pub known: String,
}

/// Parameters the analytic routers and schedulers take from the scenario.
#[derive(Clone, Copy, Debug)]
pub struct RouterParams {
    /// λ of `aoi-aware`.
    pub aoi_penalty: f64,
    /// The AoI bound of `aoi-guaranteed` in slots (None: `2·⌈V/N⌉ − 1`, from the fleet now).
    pub aoi_guarantee_slots: Option<u64>,
    /// Seconds every analytic router adds for each turn of a route (0: none;
    /// `crate::model::routing::TurnPenalty`).
    pub turn_penalty_s: f64,
}

impl Default for RouterParams {
    /// The scenario defaults (`policy.aoi_penalty` = 0.5, no fixed bound).
    fn default() -> Self {
        RouterParams {
            aoi_penalty: 0.5,
            aoi_guarantee_slots: None,
            turn_penalty_s: 0.0,
        }
    }
}

/// Builds a router by name for `network`.
pub fn router_by_name(
    name: &str,
    network: &Network,
    p: RouterParams,
) -> Result<Box<dyn Router>, UnknownName> {
    use routers::*;
    let turns = crate::model::routing::TurnPenalty(p.turn_penalty_s);
    Ok(match name {
        "shortest-free-flow" => Box::new(ShortestFreeFlow::with_penalty(network, turns)),
        "travel-time" => Box::new(Dijkstra::travel_time().with_turn_penalty(turns)),
        "aoi-aware" => Box::new(Dijkstra::aoi_aware(p.aoi_penalty).with_turn_penalty(turns)),
        "oracle" => Box::new(Dijkstra::oracle().with_turn_penalty(turns)),
        _ => {
            return Err(UnknownName {
                kind: "router",
                name: name.into(),
                known: ROUTERS.join(", "),
            })
        }
    })
}

/// Builds a scheduler by name, with the default parameters.
pub fn scheduler_by_name(name: &str, seed: u64) -> Result<Box<dyn Scheduler>, UnknownName> {
    scheduler_with(name, seed, RouterParams::default())
}

/// Builds a scheduler by name with the scenario's parameters.
pub fn scheduler_with(
    name: &str,
    seed: u64,
    p: RouterParams,
) -> Result<Box<dyn Scheduler>, UnknownName> {
    use schedulers::*;
    Ok(match name {
        "round-robin" => Box::new(RoundRobin::default()),
        "max-age-first" => Box::new(MaxAgeFirst::default()),
        "random" => Box::new(RandomScheduler::new(seed)),
        "aoi-guaranteed" => Box::new(match p.aoi_guarantee_slots {
            Some(b) => guaranteed::AoiGuaranteed::with_bound(b),
            None => guaranteed::AoiGuaranteed::default(),
        }),
        _ => {
            return Err(UnknownName {
                kind: "scheduler",
                name: name.into(),
                known: SCHEDULERS.join(", "),
            })
        }
    })
}

/// Builds `router + scheduler`.
pub fn analytic(
    router: &str,
    scheduler: &str,
    network: &Network,
    p: RouterParams,
    seed: u64,
) -> Result<Composite, UnknownName> {
    Ok(Composite {
        router: router_by_name(router, network, p)?,
        scheduler: scheduler_with(scheduler, seed, p)?,
    })
}

/// The link a next hop takes, if `next` is adjacent to `at`.
pub fn hop_link(network: &Network, at: IntersectionId, next: IntersectionId) -> Option<LinkId> {
    network.link_between(at, next)
}
