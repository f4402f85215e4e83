//! Test helpers shared by the agents' unit tests: tiny configs, random and bandit batches, and the resume and load checks every agent must pass.

use super::*;

/// A small, fast configuration for tests.
pub fn tiny(algo: Algo) -> AgentConfig {
    AgentConfig {
        algo,
        seed: 7,
        ddpg_actor_hidden: vec![16, 16],
        ddpg_critic_hidden: vec![16, 16],
        sac_actor_hidden: vec![16, 16],
        sac_critic_hidden: vec![16, 16],
        sac_value_hidden: vec![16, 16],
        ..AgentConfig::default()
    }
}

/// A batch of random transitions with γ-bootstrapping (done = 0) or terminal (done = 1).
pub fn random_batch(rng: &mut Rng, n: usize, obs_dim: usize, act_dim: usize, done: f32) -> Batch {
    let mut v = |k: usize| (0..k).map(|_| rng.normal() as f32).collect::<Vec<f32>>();
    let act = v(n * act_dim).into_iter().map(|x| x.tanh()).collect();
    let (obs, rew): (Vec<f32>, Vec<f32>) = (v(n * obs_dim), v(n));
    Batch {
        n,
        obs,
        act,
        // A second reward without extra draws, so every other test sees the same batches.
        rew_route: rew.iter().map(|r| 0.5 * r).collect(),
        rew,
        next_obs: v(n * obs_dim),
        done: vec![done; n],
    }
}

/// The 1-step bandit: reward −(a − 0.5)², terminal, uniformly random logged actions.
pub fn bandit_batch(rng: &mut Rng, n: usize) -> Batch {
    let obs: Vec<f32> = (0..2 * n).map(|_| rng.normal() as f32).collect();
    let act: Vec<f32> = (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
    let rew = act.iter().map(|a| -(a - 0.5) * (a - 0.5)).collect();
    Batch {
        n,
        next_obs: obs.clone(),
        obs,
        act,
        rew,
        done: vec![1.0; n],
        ..Batch::default()
    }
}

fn max_diff(a: &[NamedArray], b: &[NamedArray]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.data.iter().zip(&y.data).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f32::max)
}

/// state() → a differently seeded agent's load_state() → identical actions and identical
/// subsequent updates, compared with the original continuing.
pub fn check_exact_resume(cfg: &AgentConfig) {
    let (od, ad) = (3, 2);
    let mut a = build_agent(cfg, od, ad, Device::Cpu).unwrap();
    let mut rng = Rng::new(11, 0);
    for _ in 0..5 {
        let b = random_batch(&mut rng, 8, od, ad, 0.0);
        a.update(&b, &mut rng);
    }
    let saved = a.state();
    let mut b = build_agent(
        &AgentConfig {
            seed: cfg.seed + 1,
            ..cfg.clone()
        },
        od,
        ad,
        Device::Cpu,
    )
    .unwrap();
    assert!(
        max_diff(&b.state(), &saved) > 0.0,
        "a differently seeded agent differs"
    );
    b.load_state(&saved).unwrap();
    assert_eq!(b.state(), saved);
    let obs: Vec<f32> = (0..4 * od).map(|i| i as f32 * 0.1).collect();
    for explore in [false, true] {
        let (mut r1, mut r2) = (rng.clone(), rng.clone());
        assert_eq!(
            a.act(&obs, 4, explore, &mut r1),
            b.act(&obs, 4, explore, &mut r2)
        );
    }
    for _ in 0..3 {
        let batch = random_batch(&mut rng, 8, od, ad, 0.0);
        let (mut r1, mut r2) = (rng.clone(), rng.clone());
        assert_eq!(a.update(&batch, &mut r1), b.update(&batch, &mut r2));
        assert_eq!(r1.state(), r2.state());
        rng = r1;
    }
    assert_eq!(a.state(), b.state());
}

/// Missing, mis-shaped and extra tensors are refused, naming the tensor.
pub fn check_load_errors(cfg: &AgentConfig) {
    let mut a = build_agent(cfg, 3, 2, Device::Cpu).unwrap();
    let good = a.state();
    let mut missing = good.clone();
    let gone = missing.remove(1).name;
    assert!(matches!(a.load_state(&missing), Err(AgentError::MissingTensor(n)) if n == gone));
    let mut wrong = good.clone();
    wrong[0].shape = vec![wrong[0].data.len(), 1];
    let name0 = wrong[0].name.clone();
    assert!(
        matches!(a.load_state(&wrong), Err(AgentError::ShapeMismatch { name, .. }) if name == name0)
    );
    let mut short = good.clone();
    short[0].data.pop();
    assert!(matches!(
        a.load_state(&short),
        Err(AgentError::ShapeMismatch { .. })
    ));
    let mut extra = good.clone();
    extra.push(NamedArray {
        name: "stray".into(),
        shape: vec![1],
        data: vec![0.0],
    });
    assert!(matches!(a.load_state(&extra), Err(AgentError::UnexpectedTensor(n)) if n == "stray"));
    let mut dup = good.clone();
    dup.push(good[0].clone());
    assert!(matches!(
        a.load_state(&dup),
        Err(AgentError::UnexpectedTensor(_))
    ));
    let mut bad_step = good.clone();
    let k = bad_step
        .iter()
        .position(|x| x.name.ends_with(".step"))
        .unwrap();
    bad_step[k].data[0] = 0.5;
    assert!(a
        .load_state(&bad_step)
        .unwrap_err()
        .to_string()
        .contains(".step"));
    assert_eq!(a.state(), good, "a refused load changes nothing");
    a.load_state(&good).unwrap();
    let actor = a.actor_state();
    assert!(!actor.is_empty() && actor.iter().all(|x| x.name.starts_with("actor.")));
    assert_eq!(actor[..], good[..actor.len()]);
}

/// Loading `actor_state()` of another agent (obs 3, act 2) reproduces its deterministic
/// actions; `make(seed)` builds the agent, `load` is its actor loader.
pub fn check_actor_load<A: Agent>(
    make: impl Fn(u64) -> A,
    load: impl Fn(&mut A, &[NamedArray]) -> Result<(), AgentError>,
) {
    let mut src = make(7);
    let mut rng = Rng::new(12, 0);
    src.update(&random_batch(&mut rng, 8, 3, 2, 0.0), &mut rng);
    let mut dst = make(8);
    let obs: Vec<f32> = (0..6).map(|i| i as f32 * 0.3 - 1.0).collect();
    assert_ne!(
        src.act(&obs, 2, false, &mut rng),
        dst.act(&obs, 2, false, &mut rng)
    );
    let mut partial = src.actor_state();
    partial.pop();
    assert!(matches!(
        load(&mut dst, &partial),
        Err(AgentError::MissingTensor(_))
    ));
    assert!(matches!(
        load(&mut dst, &src.state()),
        Err(AgentError::UnexpectedTensor(_))
    ));
    load(&mut dst, &src.actor_state()).unwrap();
    assert_eq!(
        src.act(&obs, 2, false, &mut rng),
        dst.act(&obs, 2, false, &mut rng)
    );
}
