//! The plain types that describe a training run — its encoding, objective, configuration,
//! per-episode log and checkpoint selection — apart from the code that acts on them.
//!
//! They are what a run directory's `config.json` and `metrics.csv`, a policy file's metadata
//! and the command line share; keeping them here lets [`super::train`], [`super::run_dir`],
//! [`super::policy_file`], [`super::learned`] and [`super::select`] each depend on this module
//! instead of on one another.

use super::config::ActorShape;
use super::config::AgentConfig;
use crate::policy::decode::RbDecoding;
use crate::policy::decode::RouteDecoding;
use crate::policy::decode::RouteGuard;
use crate::policy::encoding::{
    per_link_act_dim, per_link_obs_dim, Encoder, PER_VEHICLE_ACT_DIM, PER_VEHICLE_OBS_DIM,
    PER_VEHICLE_OWN, PER_VEHICLE_PER_DIR,
};
use crate::policy::potential::ProgressPotential;
use crate::policy::slots::SlotLayout;
use crate::sim::{Environment, Scenario};
use serde::{Deserialize, Serialize};

/// The observation encodings (DESIGN.md §2): the paper's `central`; `per-vehicle`, one
/// shared actor per CV scoring the four compass directions; `per-link`, the same features
/// scored by one head per candidate out-link, so one policy acts on any network (issue #26).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EncodingKind {
    Central,
    PerVehicle,
    PerLink,
}

/// AGDRP (w′ > 0) or the paper's travel-time-only baseline (w′ = 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    Agdrp,
    TravelTime,
}

impl EncodingKind {
    pub fn name(self) -> &'static str {
        match self {
            EncodingKind::Central => "central",
            EncodingKind::PerVehicle => "per-vehicle",
            EncodingKind::PerLink => "per-link",
        }
    }

    /// Whether the actor answers one CV at a time (`per-vehicle`, `per-link`): what the
    /// server can serve and what the per-CV training terms (progress, AoI credit) apply to.
    pub fn is_per_cv(self) -> bool {
        self != EncodingKind::Central
    }

    /// The actor shape the encoding trains on `net` (`per-link`'s shared head; dense else).
    pub fn actor_shape(self, net: &crate::model::Network) -> ActorShape {
        match self {
            EncodingKind::PerLink => ActorShape::PerLink {
                own: PER_VEHICLE_OWN,
                per_link: PER_VEHICLE_PER_DIR,
                width: SlotLayout::for_network(net).width(),
            },
            _ => ActorShape::Dense,
        }
    }
    /// (obs_dim, act_dim) for a scenario.
    pub fn dims(self, env: &Environment) -> (usize, usize) {
        match self {
            EncodingKind::PerVehicle => (PER_VEHICLE_OBS_DIM, PER_VEHICLE_ACT_DIM),
            EncodingKind::PerLink => {
                let w = SlotLayout::for_network(env.network()).width();
                (per_link_obs_dim(w), per_link_act_dim(w))
            }
            EncodingKind::Central => {
                let s = env.scenario();
                (
                    Encoder::central_obs_dim(s.fleet.vehicles, env.network()),
                    Encoder::central_act_dim(s.fleet.vehicles, s.radio.rbs),
                )
            }
        }
    }
}

impl Objective {
    pub fn name(self) -> &'static str {
        match self {
            Objective::Agdrp => "agdrp",
            Objective::TravelTime => "travel-time",
        }
    }
}

/// Everything that defines a training run; saved as `DIR/config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub objective: Objective,
    pub encoding: EncodingKind,
    pub episodes: u64,
    /// Table I: 1000 steps per episode (a time-limit cut, not terminal).
    pub steps_per_episode: u64,
    pub checkpoint_every: u64,
    /// The paper uses one fixed seed for every episode; `vary_seed` uses seed + episode.
    pub vary_seed: bool,
    pub scenario: Scenario,
    /// [`super::policy_file::scenario_sha256`] of `scenario`.
    pub scenario_sha256: String,
    pub agent: AgentConfig,
    /// Per-vehicle only: weight of the progress term added to each CV's reward,
    /// `Φ(s) − Φ(s')` with `Φ` = the CV's remaining time to its destination / τ_T as
    /// `progress_potential` estimates it. Negative for detours: it gives a routing choice an
    /// immediate signal that γ = 0.9 over 100 ms slots otherwise could not carry. 0 disables
    /// it. The logged reward is always the scenario's team reward.
    #[serde(default = "default_shaping")]
    pub progress_shaping: f64,
    /// Per-vehicle only: the remaining-time estimate behind the progress term
    /// ([`ProgressPotential`]: free-flow or on the BS's T̂; with T̂, s and s′ are both valued
    /// on slot t's estimates). Run directories written before it existed used `free-flow`.
    #[serde(default)]
    pub progress_potential: ProgressPotential,
    /// Per-vehicle only: transitions kept per slot from CVs that are not deciding a next hop
    /// (all deciding CVs are kept), so routing decisions are not drowned in the replay buffer.
    /// `None` keeps every CV's transition.
    #[serde(default = "default_idle")]
    pub idle_transitions_per_step: Option<usize>,
    /// Per-vehicle only: weight λ of the CV's own AoI in its reward, `−λ·w′·AoI_v(t+1)/(V/N)`
    /// (feature 0 of the next state; 0 once it arrived), added to the team reward. The team
    /// AoI term moves by ~1/V when one CV's RB priority changes, so with V = 200 a shared actor
    /// hardly sees what its priority does; the own term credits the CV that was (or was not)
    /// granted. Not potential-based: each CV is pushed to want a grant, and the decoder then
    /// serves equal priorities stalest first. Zero under the `travel-time` objective (w′ = 0)
    /// and in files written before it existed; 0 disables it.
    #[serde(default)]
    pub aoi_credit: f64,
    /// Per-vehicle only: how the RB output ranks CVs ([`RbDecoding`]); saved in the policy
    /// file. Run directories written before it existed used the paper's `priority`.
    #[serde(default)]
    pub rb_decoding: RbDecoding,
    /// Per-vehicle only: how the four direction outputs pick a next hop ([`RouteDecoding`]);
    /// saved in the policy file. Run directories written before it existed used the paper's
    /// `argmax`.
    #[serde(default)]
    pub route_decoding: RouteDecoding,
    /// Per-vehicle, residual decodings only: which directions the decoding may pick
    /// ([`RouteGuard`]); saved in the policy file. `none` in run directories written before
    /// it existed (and not written when `none`).
    #[serde(default, skip_serializing_if = "RouteGuard::is_none")]
    pub route_guard: RouteGuard,
    /// Checkpoint selection on held-out seeds ([`super::select`]); none in files written
    /// before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<SelectConfig>,
}

fn default_shaping() -> f64 {
    1.0
}
fn default_idle() -> Option<usize> {
    Some(4)
}

impl TrainConfig {
    /// The scenario as trained: `travel-time` zeroes w′.
    /// The agent to build for this run on `net`: [`TrainConfig::agent`] with the encoding's
    /// actor shape, and under `per-link` every head that names the four direction scores
    /// (`action_mask`, `action_prior`, `route_critic`: components 0–3) widened to the
    /// network's slots. Derived, not saved, so a resumed run builds the same agent.
    pub fn agent_for(&self, net: &crate::model::Network) -> AgentConfig {
        let mut a = self.agent.clone();
        a.actor_shape = self.encoding.actor_shape(net);
        if let ActorShape::PerLink { width, .. } = a.actor_shape {
            let widen = |c: &mut Vec<usize>| {
                if *c == [0, 1, 2, 3] {
                    *c = (0..width).collect();
                }
            };
            if let Some(m) = &mut a.action_mask {
                widen(&mut m.components);
            }
            if let Some(p) = &mut a.action_prior {
                widen(&mut p.components);
            }
            if let Some(r) = &mut a.route_critic {
                widen(&mut r.components);
            }
        }
        a
    }

    pub fn effective_scenario(&self) -> Scenario {
        let mut s = self.scenario.clone();
        if self.objective == Objective::TravelTime {
            s.reward.w_aoi = 0.0;
        }
        s
    }
}

/// One row of `metrics.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    pub episode: u64,
    pub seed: u64,
    pub steps: u64,
    pub total_reward: f64,
    pub mean_reward: f64,
    pub mean_aoi_slots: f64,
    pub mean_vehicle_travel_time_s: f64,
    pub mean_road_travel_time_s: f64,
    pub arrived: usize,
    pub updates: u64,
    pub updates_per_s: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub alpha: f64,
    pub wall_s: f64,
}

/// What "best" means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SelectMetric {
    /// The highest mean episode return under the run's objective (SB3's choice).
    Return,
    /// The lowest mean vehicle travel time.
    TravelTime,
}

impl SelectMetric {
    pub fn name(self) -> &'static str {
        match self {
            SelectMetric::Return => "return",
            SelectMetric::TravelTime => "travel-time",
        }
    }
}

/// A run's checkpoint selection (`TrainConfig::select`; `--select-seeds`, `--select-metric`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectConfig {
    pub seeds: Vec<u64>,
    pub metric: SelectMetric,
}

impl SelectConfig {
    /// Refuses an empty seed list and seeds the run trains on (seed, or seed + episode with
    /// `vary_seed`): a selection on training fleets would favour the checkpoint that fits
    /// them, not the one that generalises.
    pub fn validate(&self, run: &TrainConfig) -> Result<(), String> {
        let last = if run.vary_seed {
            run.agent
                .seed
                .saturating_add(run.episodes.saturating_sub(1))
        } else {
            run.agent.seed
        };
        self.check_held_out(run.agent.seed, last)
    }

    fn check_held_out(&self, first: u64, last: u64) -> Result<(), String> {
        if self.seeds.is_empty() {
            return Err("selection seeds: none given".into());
        }
        if let Some(s) = self.seeds.iter().find(|s| (first..=last).contains(*s)) {
            let trains = if first == last {
                format!("seed {first}")
            } else {
                format!("seeds {first}..{last}")
            };
            return Err(format!(
                "selection seed {s} is a training seed (the run trains on {trains}); choose held-out seeds"
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selection_seeds_that_are_training_seeds_are_refused() {
        let sel = |seeds: Vec<u64>| SelectConfig {
            seeds,
            metric: SelectMetric::Return,
        };
        assert!(sel(vec![]).check_held_out(1, 1).is_err());
        let e = sel(vec![50, 7]).check_held_out(1, 24).unwrap_err();
        assert!(e.contains("seed 7") && e.contains("seeds 1..24"), "{e}");
        let e = sel(vec![3]).check_held_out(3, 3).unwrap_err();
        assert!(e.contains("trains on seed 3)"), "{e}");
        assert!(sel(vec![25, 5001]).check_held_out(1, 24).is_ok());
    }
}
