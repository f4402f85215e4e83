//! Checkpoint selection on held-out seeds, as Stable-Baselines3's `EvalCallback` keeps a
//! `best_model`: each checkpoint's policy acts deterministically on seeds the training never
//! drew, and the best one is copied to `DIR/best.safetensors`.
//!
//! A run's checkpoints a few thousand updates apart differ by ~10% in travel time, in both
//! directions (docs/RESULTS.md), so the last checkpoint is a draw. Selecting on seeds apart
//! from the final evaluation's turns it into a choice the final figures do not see.
//!
//! ```text
//! DIR/selection.json    the seeds, the metric, one evaluation per checkpoint, the best
//! DIR/best.safetensors  a copy of the best checkpoint's policy file
//! ```
//! The evaluation runs in the run's own scenario under its objective (a travel-time run's
//! return has w′ = 0), the policy built from the checkpoint's file as `agdrp evaluate` builds
//! it. It draws nothing from the trainer's RNG, so a run with selection trains exactly as one
//! without.

use super::checkpoint::write_atomic;
use super::evaluation::{nan_as_null, Evaluation};
use super::learned::LearnedPolicy;
use super::policy_file::PolicyFile;
use super::run_dir::{policy_rel, RunDirError};
use super::spec::{SelectConfig, SelectMetric, TrainConfig};
use crate::policy::Policy;
use crate::sim::{run_episode, seeds::seeds_spec, Environment};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

impl SelectMetric {
    /// The figure of `e` this metric reads (the mean return, or the vehicle travel time in s).
    pub fn value(self, e: &CheckpointEval) -> f64 {
        match self {
            SelectMetric::Return => e.mean_return,
            SelectMetric::TravelTime => e.mean_vehicle_travel_time_s,
        }
    }

    /// The figure compared, lower better (NaN, e.g. no CV arrived, counts as worst).
    pub fn loss(self, e: &CheckpointEval) -> f64 {
        let x = match self {
            SelectMetric::Return => -self.value(e),
            SelectMetric::TravelTime => self.value(e),
        };
        if x.is_nan() {
            f64::INFINITY
        } else {
            x
        }
    }
}

/// One checkpoint's evaluation on the selection seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointEval {
    pub episode: u64,
    #[serde(with = "nan_as_null")]
    pub arrival_rate: f64,
    #[serde(with = "nan_as_null")]
    pub mean_vehicle_travel_time_s: f64,
    #[serde(with = "nan_as_null")]
    pub mean_vehicle_travel_time_s_ci95: f64,
    #[serde(with = "nan_as_null")]
    pub mean_aoi_slots: f64,
    /// Mean total reward per episode under the run's objective.
    #[serde(with = "nan_as_null")]
    pub mean_return: f64,
    #[serde(with = "nan_as_null")]
    pub mean_return_ci95: f64,
    pub wall_s: f64,
}

impl CheckpointEval {
    /// The figures of `e`, the evaluation of the checkpoint of `episode` (the return is the
    /// mean total reward per episode, with its CI over the seeds).
    pub fn of(episode: u64, e: &Evaluation) -> Self {
        let ret = e.ci95_of(|r| r.metrics.total_reward);
        CheckpointEval {
            episode,
            arrival_rate: e.arrival_rate,
            mean_vehicle_travel_time_s: e.mean_vehicle_travel_time_s,
            mean_vehicle_travel_time_s_ci95: e.mean_vehicle_travel_time_s_ci95,
            mean_aoi_slots: e.mean_aoi_slots,
            mean_return: ret.0,
            mean_return_ci95: ret.1,
            wall_s: e.wall_s,
        }
    }
}

/// The selected checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Best {
    pub episode: u64,
    /// `policies/ep-NNNNNN.safetensors`, relative to the run directory.
    pub policy: String,
    /// The metric's figure (return: the mean return; travel-time: seconds).
    #[serde(with = "nan_as_null")]
    pub value: f64,
}

/// `DIR/selection.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    pub seeds: Vec<u64>,
    pub metric: SelectMetric,
    /// By episode.
    pub evaluations: Vec<CheckpointEval>,
    pub best: Option<Best>,
}

impl Selection {
    /// The best evaluation: the highest arrival rate first (a policy that strands CVs is never
    /// preferred for a shorter mean over those that arrived), then the metric, then the
    /// earliest episode.
    pub fn pick(&self) -> Option<&CheckpointEval> {
        let arrived = |e: &CheckpointEval| {
            if e.arrival_rate.is_nan() {
                0.0
            } else {
                e.arrival_rate
            }
        };
        let key = |e: &CheckpointEval| (-arrived(e), self.metric.loss(e), e.episode);
        self.evaluations
            .iter()
            .min_by(|a, b| key(a).partial_cmp(&key(b)).expect("no NaN in the key"))
    }
}

fn invalid(path: PathBuf, reason: String) -> RunDirError {
    RunDirError::Invalid { path, reason }
}

/// Reads `DIR/selection.json` (None if the run has none).
pub fn read_selection(dir: &Path) -> Result<Option<Selection>, RunDirError> {
    let path = dir.join("selection.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|error| RunDirError::Io {
        path: path.clone(),
        error,
    })?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| invalid(path, format!("bad selection file: {e}")))
}

/// Whether `DIR/selection.json` holds an evaluation of `episode` (false if it cannot be read).
pub fn has_evaluation(dir: &Path, episode: u64) -> bool {
    read_selection(dir)
        .ok()
        .flatten()
        .is_some_and(|s| s.evaluations.iter().any(|e| e.episode == episode))
}

/// Evaluates `file` on `seeds` in `run`'s scenario under its objective; `None` when `stop` was
/// raised (checked between seeds).
pub fn evaluate_file(
    file: &PolicyFile,
    origin: &Path,
    run: &TrainConfig,
    seeds: &[u64],
    device: tch::Device,
    stop: &AtomicBool,
) -> Result<Option<CheckpointEval>, RunDirError> {
    let scenario = run.effective_scenario();
    let failed = |reason: String| invalid(origin.into(), reason);
    let mut env = Environment::new(scenario.clone()).map_err(|e| failed(e.to_string()))?;
    let mut policy = LearnedPolicy::from_file(file, origin, &scenario, env.network(), device)
        .map_err(|e| failed(e.to_string()))?;
    let mut runs = Vec::with_capacity(seeds.len());
    for &s in seeds {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        runs.push(run_episode(&mut env, &mut policy, s).map_err(|e| failed(e.to_string()))?);
    }
    let e = Evaluation::from_runs(&scenario, policy.name(), seeds, None, runs);
    Ok(Some(CheckpointEval::of(file.meta.episodes, &e)))
}

/// Brings `DIR/selection.json` and `DIR/best.safetensors` up to date: evaluates each of
/// `episodes` (checkpoint files in `DIR/policies/`) not yet evaluated, writing the selection
/// after each so an interruption loses at most the evaluation in progress, and re-picks the
/// best under `sel.metric`. Refuses a selection file made on other seeds (it changes
/// nothing then). Returns `None` when `stop` was raised.
pub fn update(
    dir: &Path,
    run: &TrainConfig,
    sel: &SelectConfig,
    episodes: &[u64],
    device: tch::Device,
    stop: &AtomicBool,
    mut on_eval: impl FnMut(&CheckpointEval, bool),
) -> Result<Option<Selection>, RunDirError> {
    let path = dir.join("selection.json");
    let mut s = match read_selection(dir)? {
        Some(s) if s.seeds != sel.seeds => {
            return Err(invalid(
                path,
                format!(
                    "holds evaluations on seeds {}, not the {} asked for; use those seeds or move the file away",
                    seeds_spec(&s.seeds),
                    seeds_spec(&sel.seeds)
                ),
            ))
        }
        Some(s) => s,
        None => Selection {
            seeds: sel.seeds.clone(),
            metric: sel.metric,
            evaluations: Vec::new(),
            best: None,
        },
    };
    let metric_changed = s.metric != sel.metric;
    s.metric = sel.metric;
    // The episode whose policy `best.safetensors` holds: it is copied only when the pick moves.
    let mut held = s.best.as_ref().map(|b| b.episode);
    let stale = metric_changed || held != s.pick().map(|e| e.episode);
    let todo: Vec<u64> = episodes
        .iter()
        .copied()
        .filter(|e| !s.evaluations.iter().any(|x| x.episode == *e))
        .collect();
    for &e in &todo {
        let origin = dir.join(policy_rel(e));
        let file = PolicyFile::load(&origin)?;
        if file.meta.episodes != e {
            return Err(invalid(
                origin,
                format!(
                    "holds the policy of episode {}, not {e}",
                    file.meta.episodes
                ),
            ));
        }
        let Some(ev) = evaluate_file(&file, &origin, run, &sel.seeds, device, stop)? else {
            return Ok(None);
        };
        s.evaluations.push(ev.clone());
        s.evaluations.sort_by_key(|x| x.episode);
        on_eval(&ev, s.pick().map(|x| x.episode) == Some(e));
        write_selection(dir, &mut s, &mut held)?;
    }
    if todo.is_empty() && stale {
        write_selection(dir, &mut s, &mut held)?;
    }
    Ok(Some(s))
}

/// Sets `s.best` from [`Selection::pick`], copies its policy to `best.safetensors` unless
/// that already holds it (`held`, updated), and writes `selection.json` (both atomically; the
/// policy first, so the file never names a best that `best.safetensors` does not hold).
fn write_selection(
    dir: &Path,
    s: &mut Selection,
    held: &mut Option<u64>,
) -> Result<(), RunDirError> {
    s.best = s.pick().map(|e| Best {
        episode: e.episode,
        policy: policy_rel(e.episode),
        value: s.metric.value(e),
    });
    if let Some(b) = &s.best {
        if *held != Some(b.episode) {
            let src = dir.join(&b.policy);
            let bytes =
                std::fs::read(&src).map_err(|error| RunDirError::Io { path: src, error })?;
            write_atomic(&dir.join("best.safetensors"), &bytes)?;
            *held = Some(b.episode);
        }
    }
    let json = serde_json::to_string_pretty(&*s).expect("selection serialises");
    write_atomic(&dir.join("selection.json"), json.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(episode: u64, arrival_rate: f64, tt: f64, ret: f64) -> CheckpointEval {
        CheckpointEval {
            episode,
            arrival_rate,
            mean_vehicle_travel_time_s: tt,
            mean_vehicle_travel_time_s_ci95: 0.0,
            mean_aoi_slots: 1.0,
            mean_return: ret,
            mean_return_ci95: 0.0,
            wall_s: 0.0,
        }
    }

    fn picked(metric: SelectMetric, evaluations: Vec<CheckpointEval>) -> Option<u64> {
        let s = Selection {
            seeds: vec![1],
            metric,
            evaluations,
            best: None,
        };
        s.pick().map(|e| e.episode)
    }

    #[test]
    fn the_pick_prefers_arrivals_then_the_metric_then_the_earliest_checkpoint() {
        let evals = || {
            vec![
                eval(10, 1.0, 300.0, -900.0),
                eval(20, 1.0, 280.0, -950.0),
                eval(30, 0.9, 200.0, -100.0),
                eval(40, 1.0, 280.0, -950.0),
            ]
        };
        // Episode 30 strands CVs: never picked for its shorter mean or higher return.
        assert_eq!(picked(SelectMetric::TravelTime, evals()), Some(20));
        assert_eq!(picked(SelectMetric::Return, evals()), Some(10));
        assert_eq!(picked(SelectMetric::Return, vec![]), None);
    }

    #[test]
    fn a_checkpoint_with_no_figure_is_never_the_best() {
        let evals = vec![
            eval(1, 1.0, f64::NAN, f64::NAN),
            eval(2, 1.0, 900.0, -1e6),
            eval(3, f64::NAN, 100.0, 0.0),
        ];
        assert_eq!(picked(SelectMetric::TravelTime, evals.clone()), Some(2));
        assert_eq!(picked(SelectMetric::Return, evals), Some(2));
    }

    #[test]
    fn a_selection_with_nan_figures_reads_back_as_written() {
        let s = Selection {
            seeds: vec![7],
            metric: SelectMetric::TravelTime,
            evaluations: vec![eval(1, 0.0, f64::NAN, -5.0)],
            best: None,
        };
        let json = serde_json::to_string(&s).unwrap();
        assert!(
            json.contains("\"mean_vehicle_travel_time_s\":null"),
            "{json}"
        );
        let back: Selection = serde_json::from_str(&json).unwrap();
        let e = &back.evaluations[0];
        assert!(e.mean_vehicle_travel_time_s.is_nan());
        assert_eq!((e.episode, e.mean_return), (1, -5.0));
    }
}
