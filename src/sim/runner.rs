//! Runs whole episodes of a [`Policy`] in the [`Environment`], and the router × scheduler table.

use super::env::{ActionError, Environment};
use super::metrics::EpisodeMetrics;
use crate::policy::{Action, Policy, PolicyError};
use serde::Serialize;
use std::time::Instant;
use thiserror::Error;

/// Why an episode stopped early.
#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("policy {policy} produced an invalid action at slot {slot}: {source}")]
    Action {
        policy: String,
        slot: u64,
        source: ActionError,
    },
    #[error("writing the run's output at slot {slot}")]
    Output {
        slot: u64,
        #[source]
        source: std::io::Error,
    },
}

/// One episode's results with its identity and speed: the `simulate --json` object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    pub scenario: String,
    pub policy: String,
    pub seed: u64,
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
    pub wall_s: f64,
    pub steps_per_s: f64,
}

/// Runs one episode from `reset(seed)` to done.
pub fn run_episode(
    env: &mut Environment,
    policy: &mut dyn Policy,
    seed: u64,
) -> Result<RunSummary, RunError> {
    run_episode_observed(env, policy, seed, &mut |_| Ok(()))
}

/// [`run_episode`], showing the environment to `observe` after the reset and after every
/// step (e.g. [`super::fcd::FcdWriter`]); an error from it ends the episode.
pub fn run_episode_observed(
    env: &mut Environment,
    policy: &mut dyn Policy,
    seed: u64,
    observe: &mut dyn FnMut(&Environment) -> std::io::Result<()>,
) -> Result<RunSummary, RunError> {
    env.set_expose_truth(policy.needs_truth());
    policy.reset(seed);
    env.reset(seed);
    let mut action = Action::default();
    let start = Instant::now();
    let mut seen = |env: &Environment| {
        observe(env).map_err(|source| RunError::Output {
            slot: env.slot(),
            source,
        })
    };
    seen(env)?;
    while !env.is_done() {
        policy.act_into(&env.observation(), &mut action)?;
        let slot = env.slot();
        env.step(&action).map_err(|source| RunError::Action {
            policy: policy.name(),
            slot,
            source,
        })?;
        seen(env)?;
    }
    let wall_s = start.elapsed().as_secs_f64();
    let metrics = env.metrics();
    Ok(RunSummary {
        scenario: env.scenario().name.clone(),
        policy: policy.name(),
        seed,
        steps_per_s: if wall_s > 0.0 {
            metrics.steps as f64 / wall_s
        } else {
            f64::INFINITY
        },
        metrics,
        wall_s,
    })
}

/// Mean and 95% confidence half-width (Student t) of a sample; NaN entries are skipped.
pub fn mean_ci95(xs: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, f64::NAN);
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t95(n - 1) * (var / n as f64).sqrt())
}

/// Two-sided 95% Student-t quantile for `df` degrees of freedom: the table to 30, then the
/// Cornish–Fisher expansion around the normal quantile (within 10⁻³ of the exact value past
/// 30; the normal 1.96 alone would make every interval of 31–100 seeds 1–4% too narrow).
fn t95(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    if df == 0 {
        f64::NAN
    } else if df <= 30 {
        T[df - 1]
    } else {
        let (z, n) = (1.959_963_984_540_054_f64, df as f64);
        z + (z.powi(3) + z) / (4.0 * n)
            + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_t_quantile_past_the_table_matches_published_values_and_falls_toward_the_normal() {
        // Published two-sided 95% quantiles.
        for (df, t) in [(31, 2.0395), (40, 2.0211), (60, 2.0003), (120, 1.9799)] {
            assert!((t95(df) - t).abs() < 1e-3, "df {df}: {} vs {t}", t95(df));
        }
        assert!((t95(30) - 2.042).abs() < 1e-12);
        assert!(t95(31) < t95(30) && t95(1000) > 1.96 && t95(1000) < t95(31));
        assert!(t95(0).is_nan());
    }

    #[test]
    fn the_confidence_interval_of_a_known_sample() {
        let (m, h) = mean_ci95(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(m, 3.0);
        assert!((h - 2.776 * (2.5f64 / 5.0).sqrt()).abs() < 1e-9);
        assert!(mean_ci95(&[]).0.is_nan());
        assert_eq!(mean_ci95(&[f64::NAN, 2.0]).0, 2.0);
    }
}
