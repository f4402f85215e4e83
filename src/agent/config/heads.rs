//! The per-head options of an agent: a prior pulling action components toward 0, a second
//! critic for the route reward, and a mask of components that act only under a flag. Each
//! validates itself against the agent's dimensions.

use super::{bad, check_components, check_some_not_all, positive};
use crate::agent::AgentError;
use serde::{Deserialize, Serialize};

/// A quadratic pull of action components toward 0, added to the actor's loss as
/// `weight · mean_rows Σ_c a_c²` — `a` the action the policy acts with (DDPG's output, SAC's
/// tanh(μ)). Under the per-vehicle residual route decodings an output of 0 routes like their
/// base router (Dijkstra on T̂, or `aoi-aware`), so this is a prior-anchored (KL-style) regulariser for a residual policy:
/// a learned output must be worth a critic slope of `2·weight·a`. Why: on `congested` the
/// unregularised routing heads' departures from Dijkstra on T̂ went almost never to a truly
/// cheaper hop (docs/RESULTS.md, which also measures the pull).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionPrior {
    /// The action components pulled toward 0.
    pub components: Vec<usize>,
    /// The pull's weight (finite, > 0), in the critic's units (reward per unit of a²).
    pub weight: f64,
}

impl ActionPrior {
    /// The per-vehicle encoding's: the four direction scores, with `weight`.
    pub fn per_vehicle_directions(weight: f64) -> Self {
        ActionPrior {
            components: vec![0, 1, 2, 3],
            weight,
        }
    }

    /// Checks the weight and the indices against the agent's action size.
    pub fn validate(&self, act_dim: usize) -> Result<(), AgentError> {
        positive("action_prior.weight", self.weight)?;
        check_components("action_prior.components", &self.components, act_dim)?;
        if self.components.is_empty() {
            return Err(AgentError::Config(format!(
                "action_prior.components = []: must name at least one of the {act_dim} components"
            )));
        }
        Ok(())
    }
}

/// A critic per head (reward decomposition, as in van Seijen et al. 2017's hybrid reward
/// architecture): a second SAC critic pair (with its own value network or target critics)
/// regresses the *route reward* — each transition's reward without the team road-AoI term
/// and the own-AoI credit, which the trainer stores beside the full one — and the actor's
/// gradient for `components` comes from that pair alone, for the other components from the
/// full-reward pair. Why: on `congested` SAC's direction outputs route worse under the AGDRP
/// objective than under travel-time-only, and the AoI terms, which a CV's next hop barely
/// moves, add return those outputs' critic slopes must see through (docs/RESULTS.md).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteCritic {
    /// The action components trained through the route critics.
    pub components: Vec<usize>,
}

impl RouteCritic {
    /// The per-vehicle encoding's: the four direction scores.
    pub fn per_vehicle_directions() -> Self {
        RouteCritic {
            components: vec![0, 1, 2, 3],
        }
    }

    /// Checks the indices against the agent's action size: at least one, not all.
    pub fn validate(&self, act_dim: usize) -> Result<(), AgentError> {
        check_some_not_all("route_critic.components", &self.components, act_dim)
    }
}

/// Action components that act only where an observation feature says so — the per-vehicle
/// encoding's four direction scores pick a next hop only for a CV waiting at an intersection
/// (feature 1), ~7% of its replayed transitions on `congested`; elsewhere the critic's slope
/// along them is extrapolation and their entropy is free. Where the flag is off the agent
/// zeroes those components before every critic (stored, sampled and target actions alike), so
/// no gradient reaches them, and leaves their log-density out of SAC's entropy terms, whose
/// target then counts only the components in effect (as in parameterised-action RL, which
/// drops the parameters of actions not taken: Hausknecht & Stone 2016).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionMask {
    /// Observation feature that is ≥ 0.5 where `components` act.
    pub flag_feature: usize,
    /// The action components that act only there.
    pub components: Vec<usize>,
}

impl ActionMask {
    /// The per-vehicle encoding's: direction scores 0–3 act only while the CV waits (feature 1).
    pub fn per_vehicle_directions() -> Self {
        ActionMask {
            flag_feature: 1,
            components: vec![0, 1, 2, 3],
        }
    }

    /// Checks the indices against the agent's dimensions.
    pub fn validate(&self, obs_dim: usize, act_dim: usize) -> Result<(), AgentError> {
        if self.flag_feature >= obs_dim {
            return Err(bad(
                "action_mask.flag_feature",
                self.flag_feature,
                &format!("< obs_dim = {obs_dim}"),
            ));
        }
        check_some_not_all("action_mask.components", &self.components, act_dim)
    }
}

/// How the actor reads a row (issue #26 §1). `Dense`: one MLP on the whole row (the paper's,
/// and every run before this existed). `PerLink`: the row is `own` features then `width`
/// blocks of `per_link` features, one per candidate out-link; one head shared by every block
/// scores each from `[own, block]`, a second head gives the last output (the RB priority) from
/// `[own, mean of the filled blocks]` (a block is filled when its first feature is 1). The
/// weights do not depend on `width`, so the actor acts on a junction of any out-degree.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorShape {
    #[default]
    Dense,
    PerLink {
        own: usize,
        per_link: usize,
        width: usize,
    },
}

impl ActorShape {
    /// Whether it is the dense MLP (left out of saved configs).
    pub fn is_dense(&self) -> bool {
        *self == ActorShape::Dense
    }

    /// Checks a `PerLink` shape against the agent's sizes: `obs_dim = own + width·per_link`,
    /// `act_dim = width + 1`.
    pub fn validate(&self, obs_dim: usize, act_dim: usize) -> Result<(), AgentError> {
        match *self {
            ActorShape::Dense => Ok(()),
            ActorShape::PerLink {
                own,
                per_link,
                width,
            } => {
                if own == 0 || per_link == 0 || width == 0 {
                    return Err(AgentError::Config(format!(
                        "actor_shape per-link {{own: {own}, per_link: {per_link}, width: {width}}}: each must be >= 1"
                    )));
                }
                if obs_dim != own + width * per_link || act_dim != width + 1 {
                    return Err(AgentError::Config(format!(
                        "actor_shape per-link {{own: {own}, per_link: {per_link}, width: {width}}} needs obs_dim {} and act_dim {}, the agent has {obs_dim} and {act_dim}",
                        own + width * per_link,
                        width + 1
                    )));
                }
                Ok(())
            }
        }
    }
}
