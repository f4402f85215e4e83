//! Unit tests of the agent configuration: defaults, parsing and validation.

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
