//! A training run's directory: config, per-episode metrics, checkpoints and policy files.
//!
//! ```text
//! DIR/config.json                 the TrainConfig (scenario and hyperparameters included)
//! DIR/metrics.csv                 one row per episode
//! DIR/checkpoint/                 the latest full checkpoint (replaced atomically):
//!     agent.safetensors           Agent::state (weights, targets, optimiser moments, …)
//!     replay.bin                  the replay buffer
//!     trainer.json                episode counter, step counters, RNG and noise state
//! DIR/policy.safetensors          the latest actor as a self-describing policy file
//! DIR/policies/ep-NNNNNN.safetensors  the actor at each checkpoint
//! DIR/selection.json, best.safetensors  with `--select-seeds`: see [`super::select`]
//! ```
//! `--resume DIR` restores the checkpoint and continues exactly as an uninterrupted run would.
//! Only the directory's reading and writing is here; the loop that trains into it is
//! [`super::session`].

use super::checkpoint::{read_arrays, write_arrays, write_atomic, CheckpointError};
use super::noise::NoiseProcess;
use super::policy_file::{ActorKind, PolicyFile, PolicyMeta, POLICY_FORMAT, POLICY_VERSION};
use super::replay::ReplayBuffer;
use super::spec::{EpisodeLog, TrainConfig};
use super::train::Trainer;
use super::Algo;
use crate::model::rng::Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a run directory could not be written or resumed.
#[derive(Debug, Error)]
pub enum RunDirError {
    #[error(transparent)]
    File(#[from] CheckpointError),
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Policy(#[from] super::policy_file::PolicyFileError),
    #[error(transparent)]
    Agent(#[from] super::AgentError),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> RunDirError + '_ {
    move |error| RunDirError::Io {
        path: path.into(),
        error,
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainerState {
    episode: u64,
    env_steps: u64,
    updates: u64,
    rng: [u64; 4],
    noise: Vec<f32>,
}

/// Writes `config.json` for a new run (refusing to overwrite another run's).
pub fn init(dir: &Path, cfg: &TrainConfig) -> Result<(), RunDirError> {
    std::fs::create_dir_all(dir.join("policies")).map_err(io(dir))?;
    let path = dir.join("config.json");
    if path.exists() {
        return Err(RunDirError::Invalid {
            path,
            reason:
                "a run already exists here: use --resume to continue it, or choose another --out"
                    .into(),
        });
    }
    let json = serde_json::to_string_pretty(cfg).expect("config serialises");
    write_atomic(&path, json.as_bytes())?;
    Ok(())
}

/// Reads a run's `config.json`.
pub fn read_config(dir: &Path) -> Result<TrainConfig, RunDirError> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    serde_json::from_str(&text).map_err(|e| RunDirError::Invalid {
        path,
        reason: format!("bad config: {e}"),
    })
}

/// The columns of `metrics.csv`, in order (one per [`EpisodeLog`] field).
pub const METRICS_COLUMNS: [&str; 15] = [
    "episode",
    "seed",
    "steps",
    "total_reward",
    "mean_reward",
    "mean_aoi_slots",
    "mean_vehicle_travel_time_s",
    "mean_road_travel_time_s",
    "arrived",
    "updates",
    "updates_per_s",
    "critic_loss",
    "actor_loss",
    "alpha",
    "wall_s",
];

/// One `metrics.csv` row, in [`METRICS_COLUMNS`] order.
fn metrics_row(l: &EpisodeLog) -> [String; 15] {
    [
        l.episode.to_string(),
        l.seed.to_string(),
        l.steps.to_string(),
        l.total_reward.to_string(),
        l.mean_reward.to_string(),
        l.mean_aoi_slots.to_string(),
        l.mean_vehicle_travel_time_s.to_string(),
        l.mean_road_travel_time_s.to_string(),
        l.arrived.to_string(),
        l.updates.to_string(),
        l.updates_per_s.to_string(),
        l.critic_loss.to_string(),
        l.actor_loss.to_string(),
        l.alpha.to_string(),
        l.wall_s.to_string(),
    ]
}

/// Appends one episode to `metrics.csv` (writing the header for a new file).
pub fn append_metrics(dir: &Path, log: &EpisodeLog) -> Result<(), RunDirError> {
    let path = dir.join("metrics.csv");
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io(&path))?;
    if new {
        writeln!(f, "{}", METRICS_COLUMNS.join(",")).map_err(io(&path))?;
    }
    writeln!(f, "{}", metrics_row(log).join(",")).map_err(io(&path))
}

/// Reads `metrics.csv` back (for plots and resume bookkeeping).
pub fn read_metrics(dir: &Path) -> Result<Vec<EpisodeLog>, RunDirError> {
    let path = dir.join("metrics.csv");
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || RunDirError::Invalid {
            path: path.clone(),
            reason: format!("line {}: malformed row", i + 1),
        };
        if f.len() != METRICS_COLUMNS.len() {
            return Err(bad());
        }
        let n = |k: usize| f[k].parse::<f64>().map_err(|_| bad());
        out.push(EpisodeLog {
            episode: n(0)? as u64,
            seed: f[1].parse().map_err(|_| bad())?,
            steps: n(2)? as u64,
            total_reward: n(3)?,
            mean_reward: n(4)?,
            mean_aoi_slots: n(5)?,
            mean_vehicle_travel_time_s: n(6)?,
            mean_road_travel_time_s: n(7)?,
            arrived: n(8)? as usize,
            updates: n(9)? as u64,
            updates_per_s: n(10)?,
            critic_loss: n(11)?,
            actor_loss: n(12)?,
            alpha: n(13)?,
            wall_s: n(14)?,
        });
    }
    Ok(out)
}

/// The policy file for the trainer's current actor.
pub fn policy_file(t: &Trainer) -> PolicyFile {
    let cfg = &t.cfg;
    let s = &cfg.scenario;
    let net = t.env.network();
    let (actor, hidden) = match cfg.agent.algo {
        Algo::Ddpg => (
            ActorKind::Deterministic,
            cfg.agent.ddpg_actor_hidden.clone(),
        ),
        Algo::Sac => (
            ActorKind::SquashedGaussian,
            cfg.agent.sac_actor_hidden.clone(),
        ),
    };
    PolicyFile {
        meta: PolicyMeta {
            format: POLICY_FORMAT.into(),
            version: POLICY_VERSION,
            agdrp_version: env!("CARGO_PKG_VERSION").into(),
            algo: cfg.agent.algo,
            actor,
            encoding: cfg.encoding,
            objective: cfg.objective,
            obs_dim: t.agent.obs_dim(),
            act_dim: t.agent.act_dim(),
            hidden,
            scenario: s.name.clone(),
            scenario_sha256: cfg.scenario_sha256.clone(),
            vehicles: s.fleet.vehicles,
            rbs: s.radio.rbs,
            intersections: net.num_intersections(),
            links: net.num_links(),
            episodes: t.episode,
            rb_decoding: cfg.rb_decoding,
            route_decoding: cfg.route_decoding,
            route_guard: cfg.route_guard,
        },
        arrays: t.agent.actor_state(),
    }
}

/// Saves the full checkpoint and the policy files.
pub fn save(dir: &Path, t: &Trainer) -> Result<(), RunDirError> {
    let tmp = dir.join("checkpoint.tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    write_arrays(
        &tmp.join("agent.safetensors"),
        &t.agent.state(),
        &BTreeMap::new(),
    )?;
    let replay_path = tmp.join("replay.bin");
    let f = std::fs::File::create(&replay_path).map_err(io(&replay_path))?;
    let mut w = std::io::BufWriter::new(f);
    t.replay.save(&mut w).map_err(|e| RunDirError::Invalid {
        path: replay_path.clone(),
        reason: e.to_string(),
    })?;
    w.flush().map_err(io(&replay_path))?;
    let state = TrainerState {
        episode: t.episode,
        env_steps: t.env_steps,
        updates: t.updates,
        rng: t.rng.state(),
        noise: t.noise.state(),
    };
    write_atomic(
        &tmp.join("trainer.json"),
        serde_json::to_string(&state).expect("state").as_bytes(),
    )?;
    let live = dir.join("checkpoint");
    let old = dir.join("checkpoint.old");
    let _ = std::fs::remove_dir_all(&old);
    if live.exists() {
        std::fs::rename(&live, &old).map_err(io(&live))?;
    }
    std::fs::rename(&tmp, &live).map_err(io(&live))?;
    let _ = std::fs::remove_dir_all(&old);
    let pf = policy_file(t);
    pf.save(&dir.join("policy.safetensors"))?;
    pf.save(&dir.join(policy_rel(t.episode)))?;
    Ok(())
}

/// Drops `metrics.csv` rows after episode `keep`: a run killed between checkpoints left
/// them, and those episodes re-run on resume (rewritten atomically; no file, nothing to do).
fn truncate_metrics(dir: &Path, keep: u64) -> Result<(), RunDirError> {
    let path = dir.join("metrics.csv");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let kept: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(i, l)| {
            *i == 0
                || l.split(',')
                    .next()
                    .and_then(|e| e.parse::<u64>().ok())
                    .is_some_and(|e| e <= keep)
        })
        .map(|(_, l)| l)
        .collect();
    if kept.len() != text.lines().count() {
        let mut out = kept.join("\n");
        out.push('\n');
        write_atomic(&path, out.as_bytes())?;
    }
    Ok(())
}

fn read_trainer_state(path: &Path) -> Result<TrainerState, RunDirError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| RunDirError::Invalid {
        path: path.into(),
        reason: e.to_string(),
    })
}

/// The episode counter of the run's latest checkpoint, `None` when it has none (a
/// `trainer.json` that does not parse is an error naming the file and the field).
pub fn checkpoint_episode(dir: &Path) -> Result<Option<u64>, RunDirError> {
    let path = dir.join("checkpoint").join("trainer.json");
    if !path.exists() {
        return Ok(None);
    }
    read_trainer_state(&path).map(|s| Some(s.episode))
}

/// Restores the checkpoint in `dir` into a trainer built from the same config, and drops the
/// `metrics.csv` rows of episodes after it.
pub fn restore(dir: &Path, t: &mut Trainer) -> Result<(), RunDirError> {
    let ck = dir.join("checkpoint");
    let (arrays, _) = read_arrays(&ck.join("agent.safetensors"))?;
    t.agent.load_state(&arrays)?;
    let rp = ck.join("replay.bin");
    let f = std::fs::File::open(&rp).map_err(io(&rp))?;
    let replay =
        ReplayBuffer::load(std::io::BufReader::new(f)).map_err(|e| RunDirError::Invalid {
            path: rp.clone(),
            reason: e.to_string(),
        })?;
    let shape = |b: &ReplayBuffer| (b.obs_dim(), b.act_dim(), b.rewards());
    if shape(&replay) != shape(&t.replay) {
        let (o, a, r) = shape(&replay);
        let (wo, wa, wr) = shape(&t.replay);
        return Err(RunDirError::Invalid {
            path: rp,
            reason: format!(
                "holds transitions of obs {o}, act {a} with {r} reward(s); the run's config needs obs {wo}, act {wa} with {wr}"
            ),
        });
    }
    t.replay = replay;
    let s = read_trainer_state(&ck.join("trainer.json"))?;
    t.episode = s.episode;
    t.env_steps = s.env_steps;
    t.updates = s.updates;
    t.rng = Rng::from_state(s.rng);
    t.noise = NoiseProcess::from_state(&t.cfg.agent.noise, t.agent.act_dim(), s.noise)?;
    truncate_metrics(dir, t.episode)
}

/// `policies/ep-NNNNNN.safetensors`: the checkpoint file of `episode`.
pub fn policy_rel(episode: u64) -> String {
    format!("policies/ep-{episode:06}.safetensors")
}

/// The episodes of the checkpoint files in `DIR/policies/`, ascending.
pub fn checkpoint_episodes(dir: &Path) -> Result<Vec<u64>, RunDirError> {
    let p = dir.join("policies");
    let rd = std::fs::read_dir(&p).map_err(|error| RunDirError::Io {
        path: p.clone(),
        error,
    })?;
    let mut out: Vec<u64> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.strip_prefix("ep-")?
                .strip_suffix(".safetensors")?
                .parse()
                .ok()
        })
        .collect();
    out.sort_unstable();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_rows_read_back_as_written_and_rows_past_a_checkpoint_are_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let log = |e: u64| EpisodeLog {
            episode: e,
            seed: 7,
            steps: 100,
            total_reward: -12.5,
            mean_reward: -0.125,
            mean_aoi_slots: 1.5,
            mean_vehicle_travel_time_s: f64::NAN,
            mean_road_travel_time_s: 40.25,
            arrived: 3,
            updates: 90,
            updates_per_s: 45.5,
            critic_loss: 0.5,
            actor_loss: -1.0,
            alpha: 0.2,
            wall_s: 2.0,
        };
        append_metrics(dir.path(), &log(1)).unwrap();
        append_metrics(dir.path(), &log(2)).unwrap();
        let text = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        assert_eq!(text.lines().next().unwrap(), METRICS_COLUMNS.join(","));
        let back = read_metrics(dir.path()).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].episode, 2);
        assert!(back[0].mean_vehicle_travel_time_s.is_nan());
        assert_eq!(
            (back[0].mean_road_travel_time_s, back[0].arrived),
            (40.25, 3)
        );
        append_metrics(dir.path(), &log(3)).unwrap();
        truncate_metrics(dir.path(), 2).unwrap();
        let kept = read_metrics(dir.path()).unwrap();
        assert_eq!(kept.iter().map(|l| l.episode).collect::<Vec<_>>(), [1, 2]);
        truncate_metrics(&dir.path().join("none"), 2).unwrap();
    }
}
