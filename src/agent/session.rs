//! A training run in its directory: episodes, checkpoints on the schedule, and (with
//! `TrainConfig::select`) each checkpoint's evaluation on the selection seeds.
//!
//! [`super::run_dir`] reads and writes the directory, [`super::train`] runs episodes and
//! [`super::select`] evaluates checkpoints; this loop is where the three meet, so that none of
//! them needs another's.

use super::run_dir::{append_metrics, checkpoint_episodes, save, RunDirError};
use super::select::{self, CheckpointEval};
use super::spec::EpisodeLog;
use super::train::Trainer;
use std::path::Path;

/// How a [`train`] call ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainOutcome {
    Finished,
    /// Stopped by the flag; a checkpoint was saved (the interrupted episode re-runs on resume).
    Interrupted,
}

/// What [`train`] reports as it goes.
pub enum TrainEvent<'a> {
    /// An episode ended.
    Episode(&'a EpisodeLog),
    /// A checkpoint was evaluated on the selection seeds (`true`: it is now the best).
    Selected(&'a CheckpointEval, bool),
}

/// The checkpoints on `t`'s schedule (every `checkpoint_every` episodes, and the last) among
/// the files in `DIR/policies/`, up to the trainer's episode: the candidates of the selection.
fn scheduled_checkpoints(dir: &Path, t: &Trainer) -> Result<Vec<u64>, RunDirError> {
    let cfg = &t.cfg;
    Ok(checkpoint_episodes(dir)?
        .into_iter()
        .filter(|&e| e <= t.episode && (e % cfg.checkpoint_every == 0 || e == cfg.episodes))
        .collect())
}

/// Evaluates the scheduled checkpoints not yet evaluated (none without `cfg.select`); false
/// when `stop` interrupted it.
fn select_checkpoints(
    dir: &Path,
    t: &Trainer,
    device: tch::Device,
    stop: &std::sync::atomic::AtomicBool,
    on_event: &mut impl FnMut(TrainEvent<'_>),
) -> Result<bool, RunDirError> {
    let Some(sel) = &t.cfg.select else {
        return Ok(true);
    };
    let episodes = scheduled_checkpoints(dir, t)?;
    let done = select::update(dir, &t.cfg, sel, &episodes, device, stop, |e, best| {
        on_event(TrainEvent::Selected(e, best))
    })?;
    Ok(done.is_some())
}

/// Runs episodes until `t.cfg.episodes`, appending metrics and checkpointing every
/// `checkpoint_every` episodes and at the end. With `t.cfg.select`, each checkpoint's policy
/// is then evaluated on the selection seeds on `device` ([`select`]); a resumed run first
/// evaluates a checkpoint whose evaluation an interruption cut short.
pub fn train(
    dir: &Path,
    t: &mut Trainer,
    stop: &std::sync::atomic::AtomicBool,
    device: tch::Device,
    mut on_event: impl FnMut(TrainEvent<'_>),
) -> Result<TrainOutcome, RunDirError> {
    if !select_checkpoints(dir, t, device, stop, &mut on_event)? {
        return Ok(TrainOutcome::Interrupted);
    }
    while t.episode < t.cfg.episodes {
        let Some(log) = t.run_episode(stop) else {
            save(dir, t)?;
            return Ok(TrainOutcome::Interrupted);
        };
        append_metrics(dir, &log)?;
        on_event(TrainEvent::Episode(&log));
        if t.episode % t.cfg.checkpoint_every == 0 || t.episode == t.cfg.episodes {
            save(dir, t)?;
            if !select_checkpoints(dir, t, device, stop, &mut on_event)? {
                return Ok(TrainOutcome::Interrupted);
            }
        }
    }
    Ok(TrainOutcome::Finished)
}
