//! The replay memory (paper Table I: 10⁶ transitions), a memory-lean ring buffer.
//!
//! Observations (`obs` and `next_obs`) are stored as IEEE half floats — the encodings are
//! normalised features, so 11 significant bits lose nothing the networks can use — and actions,
//! rewards and done flags as `f32`. A buffer keeps one reward per transition, or two
//! ([`ReplayBuffer::with_route_reward`]: the full reward and the route reward an agent with a
//! [`super::config::RouteCritic`] learns from). Storage grows lazily with the data (never
//! beyond the capacity, never allocated up front), so a 10⁶-transition buffer costs memory
//! only once it is full. Sampling is uniform with replacement from the caller's [`Rng`].
//!
//! # File format (version 2, little-endian)
//! ```text
//! magic    8 bytes  b"AGDRPRB\0"
//! version  u32      2
//! obs_dim, act_dim, capacity, cursor, len, rewards   u64 each (rewards: 1 or 2)
//! obs      len·obs_dim f16   slot order 0..len (physical, so sampling resumes exactly)
//! next_obs len·obs_dim f16
//! act      len·act_dim f32
//! rew      len f32
//! rew_route len f32          only where rewards = 2
//! done     len f32
//! checksum u64      FNV-1a 64 of every byte from `version` to the end of `done`
//! ```
//! Version 1 (the same without `rewards` and `rew_route`) still reads, as a one-reward buffer.
//! A short file is reported as truncated, a header that cannot describe a valid buffer or a
//! checksum mismatch as corrupt.

use super::Batch;
use crate::model::rng::Rng;
use half::f16;
use std::io;
use thiserror::Error;

/// Observations are clipped to the f16 range on the way in: past it they would become ±inf.
const F16_MAX: f32 = 65504.0;

const MAGIC: &[u8; 8] = b"AGDRPRB\0";
/// The file format version [`ReplayBuffer::save`] writes; [`ReplayBuffer::load`] reads it and
/// every earlier one.
pub const REPLAY_FORMAT_VERSION: u32 = 2;
const CHUNK: usize = 1 << 16;

/// Why a replay file could not be written or read.
#[derive(Debug, Error)]
pub enum ReplayError {
    #[error("replay buffer I/O error: {0}")]
    Io(#[from] io::Error),
    #[error("not a replay buffer file (bad magic bytes)")]
    BadMagic,
    #[error(
        "replay buffer format version {got} is not supported (this build reads versions 1 to {want})"
    )]
    Version { got: u32, want: u32 },
    #[error("replay buffer file is truncated (ended inside {0})")]
    Truncated(&'static str),
    #[error("replay buffer file is corrupt: {0}")]
    Corrupt(String),
}

/// A ring buffer of transitions `(s, a, r, s', done)`.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    /// Next slot to write once full (== len while filling).
    cursor: usize,
    len: usize,
    obs: Vec<f16>,
    next_obs: Vec<f16>,
    act: Vec<f32>,
    rew: Vec<f32>,
    /// The route reward, in a two-reward buffer.
    rew_route: Option<Vec<f32>>,
    done: Vec<f32>,
}

/// Appends `src` to `v`, growing its allocation by 1.5× at most up to `max` elements.
fn append<T: Copy>(v: &mut Vec<T>, src: impl ExactSizeIterator<Item = T>, max: usize) {
    let need = v.len() + src.len();
    if need > v.capacity() {
        let target = (v.capacity() + v.capacity() / 2)
            .max(need)
            .max(1024)
            .min(max.max(need));
        v.reserve_exact(target - v.len());
    }
    v.extend(src);
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` (≥ 1) transitions; allocates nothing yet.
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        assert!(
            obs_dim > 0 && act_dim > 0 && capacity > 0,
            "replay dims and capacity must be >= 1"
        );
        ReplayBuffer {
            obs_dim,
            act_dim,
            capacity,
            cursor: 0,
            len: 0,
            obs: Vec::new(),
            next_obs: Vec::new(),
            act: Vec::new(),
            rew: Vec::new(),
            rew_route: None,
            done: Vec::new(),
        }
    }

    /// This (empty) buffer, keeping a second reward per transition: [`ReplayBuffer::push`]
    /// then takes `[full, route]` and every [`Batch`] carries `rew_route`.
    pub fn with_route_reward(mut self) -> Self {
        assert!(self.is_empty(), "with_route_reward on a filled buffer");
        self.rew_route = Some(Vec::new());
        self
    }

    /// Rewards per transition: 1, or 2 with a route reward.
    pub fn rewards(&self) -> usize {
        1 + self.rew_route.is_some() as usize
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// Transitions stored (≤ capacity).
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Memory one stored transition takes (the buffer's footprint is about `len ×` this).
    pub fn bytes_per_transition(&self) -> usize {
        2 * self.obs_dim * std::mem::size_of::<f16>()
            + (self.act_dim + 1 + self.rewards()) * std::mem::size_of::<f32>()
    }

    /// Stores a transition, overwriting the oldest once full. `rew` holds
    /// [`ReplayBuffer::rewards`] values: the reward, then (in a two-reward buffer) the route
    /// reward.
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: &[f32], next_obs: &[f32], done: bool) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        assert_eq!(obs.len(), od, "replay push: obs length");
        assert_eq!(next_obs.len(), od, "replay push: next_obs length");
        assert_eq!(act.len(), ad, "replay push: act length");
        assert_eq!(rew.len(), self.rewards(), "replay push: rewards");
        let d = if done { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            let cap = self.capacity;
            append(
                &mut self.obs,
                obs.iter()
                    .map(|&x| f16::from_f32(x.clamp(-F16_MAX, F16_MAX))),
                cap * od,
            );
            append(
                &mut self.next_obs,
                next_obs
                    .iter()
                    .map(|&x| f16::from_f32(x.clamp(-F16_MAX, F16_MAX))),
                cap * od,
            );
            append(&mut self.act, act.iter().copied(), cap * ad);
            append(&mut self.rew, std::iter::once(rew[0]), cap);
            if let Some(r) = &mut self.rew_route {
                append(r, std::iter::once(rew[1]), cap);
            }
            append(&mut self.done, std::iter::once(d), cap);
            self.len += 1;
            self.cursor = self.len % self.capacity;
        } else {
            let i = self.cursor;
            for (o, &x) in self.obs[i * od..(i + 1) * od].iter_mut().zip(obs) {
                *o = f16::from_f32(x.clamp(-F16_MAX, F16_MAX));
            }
            for (o, &x) in self.next_obs[i * od..(i + 1) * od].iter_mut().zip(next_obs) {
                *o = f16::from_f32(x.clamp(-F16_MAX, F16_MAX));
            }
            self.act[i * ad..(i + 1) * ad].copy_from_slice(act);
            self.rew[i] = rew[0];
            if let Some(r) = &mut self.rew_route {
                r[i] = rew[1];
            }
            self.done[i] = d;
            self.cursor = (i + 1) % self.capacity;
        }
    }

    /// `batch_size` transitions drawn uniformly with replacement (one `rng.below` each).
    /// Panics on an empty buffer.
    pub fn sample(&self, batch_size: usize, rng: &mut Rng) -> Batch {
        assert!(self.len > 0, "sample from an empty replay buffer");
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut b = Batch {
            n: batch_size,
            obs: Vec::with_capacity(batch_size * od),
            act: Vec::with_capacity(batch_size * ad),
            rew: Vec::with_capacity(batch_size),
            rew_route: Vec::with_capacity(if self.rew_route.is_some() {
                batch_size
            } else {
                0
            }),
            next_obs: Vec::with_capacity(batch_size * od),
            done: Vec::with_capacity(batch_size),
        };
        for _ in 0..batch_size {
            let i = rng.below(self.len);
            b.obs
                .extend(self.obs[i * od..(i + 1) * od].iter().map(|x| x.to_f32()));
            b.next_obs.extend(
                self.next_obs[i * od..(i + 1) * od]
                    .iter()
                    .map(|x| x.to_f32()),
            );
            b.act.extend_from_slice(&self.act[i * ad..(i + 1) * ad]);
            b.rew.push(self.rew[i]);
            if let Some(r) = &self.rew_route {
                b.rew_route.push(r[i]);
            }
            b.done.push(self.done[i]);
        }
        b
    }
}

mod file;

#[cfg(test)]
mod tests;
