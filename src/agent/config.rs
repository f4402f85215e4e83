//! Agent hyper-parameters: [`AgentConfig`], whose defaults are the paper's Table I.
//!
//! Table I fixes the replay size (10⁶), mini-batch (32), γ = 0.9, τ = 0.01 and the hidden
//! layers (SAC actor [1024, 512], critics [1024, 512, 256], value [256, 256]; DDPG actor and
//! critic [400, 300]). The paper does not give learning rates, the entropy-temperature schedule
//! or the exploration noise; the defaults for those are the usual ones (3·10⁻⁴ everywhere,
//! automatic entropy tuning with target −|A|, Ornstein–Uhlenbeck σ = 0.2, θ = 0.15 as in
//! Lillicrap et al. 2016). Every field has a default, so a TOML/JSON file names only what it
//! changes; unknown fields are rejected so a typo is not silently ignored.

use super::AgentError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which learning algorithm (paper §III).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Soft actor–critic (Haarnoja et al. 2018), the paper's best performer.
    #[default]
    Sac,
    /// Deep deterministic policy gradient (Lillicrap et al. 2016).
    Ddpg,
}

impl Algo {
    /// The lower-case name used on the command line and in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Algo::Sac => "sac",
            Algo::Ddpg => "ddpg",
        }
    }
}

impl fmt::Display for Algo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Algo {
    type Err = AgentError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "sac" => Ok(Algo::Sac),
            "ddpg" => Ok(Algo::Ddpg),
            _ => Err(AgentError::Config(format!(
                "unknown algorithm {s:?} (expected \"sac\" or \"ddpg\")"
            ))),
        }
    }
}

/// The kind of DDPG exploration noise.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    /// Ornstein–Uhlenbeck, temporally correlated (Lillicrap et al. 2016).
    #[default]
    Ou,
    /// I.i.d. N(0, σ²) per action component.
    Gaussian,
}

/// DDPG exploration noise (see [`super::noise::NoiseProcess`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub kind: NoiseKind,
    /// Standard deviation of the driving noise (≥ 0).
    pub sigma: f64,
    /// OU mean-reversion rate (≥ 0; unused for Gaussian).
    pub theta: f64,
    /// OU time step (> 0; unused for Gaussian).
    pub dt: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            kind: NoiseKind::Ou,
            sigma: 0.2,
            theta: 0.15,
            dt: 1.0,
        }
    }
}

impl NoiseConfig {
    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), AgentError> {
        non_negative("noise.sigma", self.sigma)?;
        non_negative("noise.theta", self.theta)?;
        positive("noise.dt", self.dt)
    }
}

/// Everything that defines an agent and its training schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    pub algo: Algo,
    /// Seeds the network initialisation (the caller's [`crate::model::rng::Rng`] drives the
    /// rest).
    pub seed: u64,
    /// Discount factor γ ∈ [0, 1].
    pub gamma: f64,
    /// Soft target-update coefficient τ ∈ (0, 1].
    pub tau: f64,
    /// Mini-batch size N_Tran (≥ 1).
    pub batch_size: usize,
    /// Replay memory capacity in transitions (≥ 1).
    pub replay_capacity: usize,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// SAC value network V(s) learning rate.
    pub value_lr: f64,
    /// SAC entropy-temperature (log φ) learning rate.
    pub alpha_lr: f64,
    pub ddpg_actor_hidden: Vec<usize>,
    pub ddpg_critic_hidden: Vec<usize>,
    pub sac_actor_hidden: Vec<usize>,
    pub sac_critic_hidden: Vec<usize>,
    pub sac_value_hidden: Vec<usize>,
    /// `true`: the paper's SAC with a value network V and a target V (Haarnoja et al. 2018a);
    /// `false`: the value-free SAC (2018b) whose critic target uses twin target critics.
    pub sac_value_network: bool,
    /// Tune the entropy temperature φ automatically; `false` keeps φ = `init_alpha`.
    pub auto_entropy: bool,
    /// Initial (or, without auto tuning, fixed) entropy temperature φ > 0.
    pub init_alpha: f64,
    /// Target entropy ē for automatic tuning; `None` → −act_dim.
    pub target_entropy: Option<f64>,
    /// DDPG exploration noise.
    pub noise: NoiseConfig,
    /// Environment steps with uniformly random actions before learning starts.
    pub warmup_steps: u64,
    /// Gradient updates per environment step (≥ 1).
    pub updates_per_step: usize,
    /// Clip each network's global gradient norm to this value (> 0); `None` = no clipping.
    pub grad_clip_norm: Option<f64>,
    /// Action components that have an effect only in some states ([`ActionMask`]); `None`:
    /// every component always counts (the paper's formulation, and every run before it).
    pub action_mask: Option<ActionMask>,
    /// Pulls some action components toward 0 in the actor's loss ([`ActionPrior`]); `None`:
    /// the actor follows the critic alone (the paper's, and every run before it).
    pub action_prior: Option<ActionPrior>,
    /// SAC only: action components trained through a second critic pair that learns the
    /// reward without its AoI terms ([`RouteCritic`]); `None`: one critic pair for every
    /// component (the paper's, and every run before it).
    pub route_critic: Option<RouteCritic>,
}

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

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            algo: Algo::Sac,
            seed: 0,
            gamma: 0.9,
            tau: 0.01,
            batch_size: 32,
            replay_capacity: 1_000_000,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            value_lr: 3e-4,
            alpha_lr: 3e-4,
            ddpg_actor_hidden: vec![400, 300],
            ddpg_critic_hidden: vec![400, 300],
            sac_actor_hidden: vec![1024, 512],
            sac_critic_hidden: vec![1024, 512, 256],
            sac_value_hidden: vec![256, 256],
            sac_value_network: true,
            auto_entropy: true,
            init_alpha: 0.2,
            target_entropy: None,
            noise: NoiseConfig::default(),
            warmup_steps: 1000,
            updates_per_step: 1,
            grad_clip_norm: None,
            action_mask: None,
            action_prior: None,
            route_critic: None,
        }
    }
}

impl AgentConfig {
    /// Table I of the paper (the same as [`Default`]) for `algo`.
    pub fn table_i(algo: Algo) -> Self {
        AgentConfig {
            algo,
            ..AgentConfig::default()
        }
    }

    /// Checks every field, naming the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), AgentError> {
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(bad("gamma", self.gamma, "in [0, 1]"));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(bad("tau", self.tau, "in (0, 1]"));
        }
        if self.batch_size == 0 {
            return Err(bad("batch_size", 0, ">= 1"));
        }
        if self.replay_capacity == 0 {
            return Err(bad("replay_capacity", 0, ">= 1"));
        }
        if self.updates_per_step == 0 {
            return Err(bad("updates_per_step", 0, ">= 1"));
        }
        positive("actor_lr", self.actor_lr)?;
        positive("critic_lr", self.critic_lr)?;
        positive("value_lr", self.value_lr)?;
        positive("alpha_lr", self.alpha_lr)?;
        positive("init_alpha", self.init_alpha)?;
        for (name, h) in [
            ("ddpg_actor_hidden", &self.ddpg_actor_hidden),
            ("ddpg_critic_hidden", &self.ddpg_critic_hidden),
            ("sac_actor_hidden", &self.sac_actor_hidden),
            ("sac_critic_hidden", &self.sac_critic_hidden),
            ("sac_value_hidden", &self.sac_value_hidden),
        ] {
            if h.is_empty() || h.contains(&0) {
                return Err(AgentError::Config(format!(
                    "{name} = {h:?}: must list at least one layer, every size >= 1"
                )));
            }
        }
        if let Some(e) = self.target_entropy {
            if !e.is_finite() {
                return Err(bad("target_entropy", e, "finite"));
            }
        }
        if let Some(c) = self.grad_clip_norm {
            positive("grad_clip_norm", c)?;
        }
        if self.route_critic.is_some() && self.algo != Algo::Sac {
            return Err(AgentError::Config(format!(
                "route_critic is implemented for SAC only, not {}",
                self.algo
            )));
        }
        self.noise.validate()
    }

    /// The SAC target entropy ē for an action space of `act_dim` components.
    pub fn target_entropy_for(&self, act_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(act_dim as f64))
    }
}

fn bad(field: &str, value: impl fmt::Display, range: &str) -> AgentError {
    AgentError::Config(format!("{field} = {value}: must be {range}"))
}

fn positive(field: &str, v: f64) -> Result<(), AgentError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "finite and > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), AgentError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "finite and >= 0"))
    }
}

/// `components` (the config field `field`) are distinct indices below `act_dim`.
fn check_components(field: &str, components: &[usize], act_dim: usize) -> Result<(), AgentError> {
    let mut seen = vec![false; act_dim];
    for &c in components {
        if c >= act_dim || std::mem::replace(&mut seen[c], true) {
            return Err(AgentError::Config(format!(
                "{field} = {components:?}: each must be distinct and < act_dim = {act_dim}"
            )));
        }
    }
    Ok(())
}

/// [`check_components`], and at least one but not all of the `act_dim` components.
fn check_some_not_all(field: &str, components: &[usize], act_dim: usize) -> Result<(), AgentError> {
    check_components(field, components, act_dim)?;
    if components.is_empty() || components.len() == act_dim {
        return Err(AgentError::Config(format!(
            "{field} = {components:?}: must name at least one and not all {act_dim} components"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_of(cfg: AgentConfig) -> String {
        cfg.validate()
            .expect_err("config should be rejected")
            .to_string()
    }

    #[test]
    fn the_default_is_table_i_and_valid() {
        let c = AgentConfig::default();
        c.validate().unwrap();
        assert_eq!(
            (c.gamma, c.tau, c.batch_size, c.replay_capacity),
            (0.9, 0.01, 32, 1_000_000)
        );
        assert_eq!(c.sac_actor_hidden, [1024, 512]);
        assert_eq!(c.sac_critic_hidden, [1024, 512, 256]);
        assert_eq!(c.sac_value_hidden, [256, 256]);
        assert_eq!(c.ddpg_actor_hidden, [400, 300]);
        assert_eq!(c.ddpg_critic_hidden, [400, 300]);
        assert_eq!(AgentConfig::table_i(Algo::Ddpg).algo, Algo::Ddpg);
        assert_eq!(c.target_entropy_for(5), -5.0);
    }

    #[test]
    fn bad_fields_are_named_with_their_range() {
        assert!(err_of(AgentConfig {
            gamma: 1.5,
            ..Default::default()
        })
        .contains("gamma = 1.5: must be in [0, 1]"));
        assert!(err_of(AgentConfig {
            tau: 0.0,
            ..Default::default()
        })
        .contains("tau"));
        assert!(err_of(AgentConfig {
            batch_size: 0,
            ..Default::default()
        })
        .contains("batch_size"));
        assert!(err_of(AgentConfig {
            critic_lr: f64::NAN,
            ..Default::default()
        })
        .contains("critic_lr"));
        assert!(err_of(AgentConfig {
            actor_lr: -1.0,
            ..Default::default()
        })
        .contains("actor_lr"));
        assert!(err_of(AgentConfig {
            sac_value_hidden: vec![],
            ..Default::default()
        })
        .contains("sac_value_hidden"));
        assert!(err_of(AgentConfig {
            ddpg_actor_hidden: vec![4, 0],
            ..Default::default()
        })
        .contains("ddpg_actor_hidden"));
        assert!(err_of(AgentConfig {
            grad_clip_norm: Some(0.0),
            ..Default::default()
        })
        .contains("grad_clip_norm"));
        assert!(err_of(AgentConfig {
            target_entropy: Some(f64::INFINITY),
            ..Default::default()
        })
        .contains("target_entropy"));
        let noise = NoiseConfig {
            dt: 0.0,
            ..Default::default()
        };
        assert!(err_of(AgentConfig {
            noise,
            ..Default::default()
        })
        .contains("noise.dt"));
        assert!(err_of(AgentConfig {
            updates_per_step: 0,
            ..Default::default()
        })
        .contains("updates_per_step"));
    }

    #[test]
    fn a_route_critic_is_sac_only_and_names_some_but_not_all_components() {
        let rc = |components: Vec<usize>| RouteCritic { components };
        assert!(err_of(AgentConfig {
            algo: Algo::Ddpg,
            route_critic: Some(rc(vec![0])),
            ..Default::default()
        })
        .contains("route_critic is implemented for SAC only, not ddpg"));
        rc(vec![0, 1, 2, 3]).validate(5).unwrap();
        for (bad, want) in [
            (vec![], "at least one"),
            (vec![0, 1, 2, 3, 4], "not all 5"),
            (vec![5], "< act_dim = 5"),
            (vec![1, 1], "distinct"),
        ] {
            let e = rc(bad).validate(5).unwrap_err().to_string();
            assert!(
                e.contains("route_critic.components") && e.contains(want),
                "{e}"
            );
        }
        let c: AgentConfig = toml::from_str("[route_critic]\ncomponents = [0, 1]\n").unwrap();
        assert_eq!(c.route_critic, Some(rc(vec![0, 1])));
        assert!(toml::from_str::<AgentConfig>("[route_critic]\ncomponent = [0]\n").is_err());
    }

    #[test]
    fn a_partial_file_takes_defaults_and_unknown_fields_are_rejected() {
        let c: AgentConfig =
            toml::from_str("algo = \"ddpg\"\ngamma = 0.5\n[noise]\nkind = \"gaussian\"\n").unwrap();
        assert_eq!(c.algo, Algo::Ddpg);
        assert_eq!(c.gamma, 0.5);
        assert_eq!(c.noise.kind, NoiseKind::Gaussian);
        assert_eq!(c.noise.sigma, 0.2);
        assert_eq!(c.batch_size, 32);
        assert!(toml::from_str::<AgentConfig>("gama = 0.5\n").is_err());
        assert!(toml::from_str::<AgentConfig>("[noise]\nsigm = 1.0\n").is_err());
        let back: AgentConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn algo_names_parse_and_print() {
        assert_eq!("sac".parse::<Algo>().unwrap(), Algo::Sac);
        assert_eq!("DDPG".parse::<Algo>().unwrap(), Algo::Ddpg);
        assert!("td3".parse::<Algo>().is_err());
        assert_eq!(Algo::Ddpg.to_string(), "ddpg");
        assert_eq!(serde_json::to_string(&Algo::Sac).unwrap(), "\"sac\"");
    }
}
