//! Unit tests of the experiment's arguments, configs and shell quoting.

use super::train::config_diff;
use super::*;
use crate::cli::load_scenario;

/// The arguments of an experiment on the `tiny` scenario with every knob at its default.
fn tiny_args(episodes: u64, steps_per_episode: u64, set: Vec<String>) -> ExperimentArgs {
    ExperimentArgs {
        scenario: "tiny".into(),
        out: PathBuf::from("x"),
        episodes,
        steps_per_episode,
        checkpoint_every: 10,
        encoding: EncodingKind::PerVehicle,
        eval_seeds: Seeds(vec![1]),
        seed: 1,
        vary_seed: false,
        knobs: Knobs {
            set,
            device: "cpu".into(),
            torch_threads: 1,
            progress_shaping: 1.0,
            idle_transitions: 4,
            aoi_credit: 1.0,
            progress_potential: crate::policy::potential::ProgressPotential::FreeFlow,
            rb_decoding: crate::policy::decode::RbDecoding::AoiWeighted,
            route_decoding: crate::policy::decode::RouteDecoding::Argmax,
            route_guard: crate::policy::decode::RouteGuard::None,
            mask_idle_directions: false,
            route_prior_weight: 0.0,
            route_critic: false,
            select_seeds: None,
            select_metric: crate::agent::spec::SelectMetric::Return,
        },
        quiet: true,
    }
}

#[test]
fn shell_quoting_leaves_plain_words_and_quotes_the_rest() {
    assert_eq!(shell_quote("--set"), "--set");
    assert_eq!(shell_quote("warmup_steps=20"), "warmup_steps=20");
    assert_eq!(
        shell_quote("sac_actor_hidden=[16,16]"),
        "'sac_actor_hidden=[16,16]'"
    );
    assert_eq!(shell_quote("it's"), "'it'\\''s'");
    assert_eq!(shell_quote(""), "''");
}

#[test]
fn config_differences_name_the_fields_and_ignore_episodes() {
    let scenario = load_scenario("tiny").unwrap();
    let args = tiny_args(3, 10, vec![]);
    let a = train_config(&scenario, Algo::Sac, Objective::Agdrp, &args).unwrap();
    let mut b = a.clone();
    b.episodes = 99;
    assert!(config_diff(&a, &b).is_empty());
    let roundtrip: TrainConfig =
        serde_json::from_str(&serde_json::to_string_pretty(&a).unwrap()).unwrap();
    assert!(config_diff(&roundtrip, &a).is_empty());
    b.agent.sac_actor_hidden = vec![8];
    b.steps_per_episode = 11;
    assert_eq!(
        config_diff(&a, &b),
        vec!["agent.sac_actor_hidden", "steps_per_episode"]
    );
}

#[test]
fn the_experiment_refuses_to_override_the_algorithm_or_seed() {
    let scenario = load_scenario("tiny").unwrap();
    let mut args = tiny_args(1, 1, vec!["algo=ddpg".into()]);
    let e = train_config(&scenario, Algo::Sac, Objective::Agdrp, &args).unwrap_err();
    assert!(e.to_string().contains("--set algo"), "{e}");
    args.knobs.set = vec!["gamma=0.5".into()];
    let c = train_config(&scenario, Algo::Ddpg, Objective::TravelTime, &args).unwrap();
    assert_eq!((c.agent.gamma, c.agent.algo), (0.5, Algo::Ddpg));
    // --route-critic goes to the SAC-AGDRP run only.
    args.knobs.route_critic = true;
    for (algo, objective, has) in [
        (Algo::Sac, Objective::Agdrp, true),
        (Algo::Sac, Objective::TravelTime, false),
        (Algo::Ddpg, Objective::Agdrp, false),
    ] {
        let c = train_config(&scenario, algo, objective, &args).unwrap();
        assert_eq!(c.agent.route_critic.is_some(), has, "{algo} {objective:?}");
    }
}
