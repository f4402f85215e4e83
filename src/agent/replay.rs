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
use std::io::{self, Read, Write};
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

    /// Writes the buffer in the versioned format described in the module header.
    pub fn save(&self, w: impl Write) -> io::Result<()> {
        let mut w = io::BufWriter::with_capacity(CHUNK, w);
        w.write_all(MAGIC)?;
        let mut h = Fnv::new();
        let mut put = |w: &mut io::BufWriter<_>, bytes: &[u8]| -> io::Result<()> {
            h.update(bytes);
            w.write_all(bytes)
        };
        put(&mut w, &REPLAY_FORMAT_VERSION.to_le_bytes())?;
        for x in [
            self.obs_dim,
            self.act_dim,
            self.capacity,
            self.cursor,
            self.len,
            self.rewards(),
        ] {
            put(&mut w, &(x as u64).to_le_bytes())?;
        }
        let mut buf = Vec::with_capacity(CHUNK * 4);
        for v in [&self.obs, &self.next_obs] {
            for c in v.chunks(CHUNK) {
                buf.clear();
                buf.extend(c.iter().flat_map(|x| x.to_bits().to_le_bytes()));
                put(&mut w, &buf)?;
            }
        }
        let route = self.rew_route.as_ref();
        for v in [Some(&self.act), Some(&self.rew), route, Some(&self.done)]
            .into_iter()
            .flatten()
        {
            for c in v.chunks(CHUNK) {
                buf.clear();
                buf.extend(c.iter().flat_map(|x| x.to_le_bytes()));
                put(&mut w, &buf)?;
            }
        }
        w.write_all(&h.finish().to_le_bytes())?;
        w.flush()
    }

    /// Reads a buffer written by [`ReplayBuffer::save`], verifying header and checksum.
    pub fn load(r: impl Read) -> Result<Self, ReplayError> {
        let mut r = io::BufReader::with_capacity(CHUNK, r);
        let mut magic = [0u8; 8];
        read_exact(&mut r, &mut magic, "the magic bytes")?;
        if &magic != MAGIC {
            return Err(ReplayError::BadMagic);
        }
        let mut h = Fnv::new();
        let mut v4 = [0u8; 4];
        read_exact(&mut r, &mut v4, "the header")?;
        h.update(&v4);
        let version = u32::from_le_bytes(v4);
        if !(1..=REPLAY_FORMAT_VERSION).contains(&version) {
            return Err(ReplayError::Version {
                got: version,
                want: REPLAY_FORMAT_VERSION,
            });
        }
        // Version 1 has no `rewards` field: one reward.
        let mut head = [0usize, 0, 0, 0, 0, 1];
        let fields = if version == 1 { 5 } else { 6 };
        for x in &mut head[..fields] {
            let mut b = [0u8; 8];
            read_exact(&mut r, &mut b, "the header")?;
            h.update(&b);
            *x = usize::try_from(u64::from_le_bytes(b)).map_err(|_| {
                ReplayError::Corrupt("header value does not fit this machine".into())
            })?;
        }
        let [obs_dim, act_dim, capacity, cursor, len, rewards] = head;
        let corrupt = |s: String| Err(ReplayError::Corrupt(s));
        if !(1..=2).contains(&rewards) {
            return corrupt(format!(
                "header has {rewards} rewards per transition (1 or 2)"
            ));
        }
        if obs_dim == 0 || act_dim == 0 || capacity == 0 {
            return corrupt(format!(
                "header has obs_dim {obs_dim}, act_dim {act_dim}, capacity {capacity}"
            ));
        }
        if len > capacity || cursor >= capacity || (len < capacity && cursor != len) {
            return corrupt(format!(
                "header has len {len}, cursor {cursor} for capacity {capacity}"
            ));
        }
        let (n_obs, n_act) = match (len.checked_mul(obs_dim), len.checked_mul(act_dim)) {
            (Some(a), Some(b)) if a.checked_mul(4).is_some() && b.checked_mul(4).is_some() => {
                (a, b)
            }
            _ => return corrupt(format!("header sizes overflow (len {len})")),
        };
        let obs = read_vec(&mut r, &mut h, n_obs, 2, "obs", |b| {
            f16::from_bits(u16::from_le_bytes([b[0], b[1]]))
        })?;
        let next_obs = read_vec(&mut r, &mut h, n_obs, 2, "next_obs", |b| {
            f16::from_bits(u16::from_le_bytes([b[0], b[1]]))
        })?;
        let f32_of = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let act = read_vec(&mut r, &mut h, n_act, 4, "act", f32_of)?;
        let rew = read_vec(&mut r, &mut h, len, 4, "rew", f32_of)?;
        let rew_route = if rewards == 2 {
            Some(read_vec(&mut r, &mut h, len, 4, "rew_route", f32_of)?)
        } else {
            None
        };
        let done = read_vec(&mut r, &mut h, len, 4, "done", f32_of)?;
        let mut sum = [0u8; 8];
        read_exact(&mut r, &mut sum, "the checksum")?;
        if u64::from_le_bytes(sum) != h.finish() {
            return corrupt("checksum mismatch".into());
        }
        if let Some(d) = done.iter().find(|&&d| d != 0.0 && d != 1.0) {
            return corrupt(format!("done flag {d} is neither 0 nor 1"));
        }
        Ok(ReplayBuffer {
            obs_dim,
            act_dim,
            capacity,
            cursor,
            len,
            obs,
            next_obs,
            act,
            rew,
            rew_route,
            done,
        })
    }
}

fn read_exact(r: &mut impl Read, buf: &mut [u8], what: &'static str) -> Result<(), ReplayError> {
    r.read_exact(buf).map_err(|e| match e.kind() {
        io::ErrorKind::UnexpectedEof => ReplayError::Truncated(what),
        _ => ReplayError::Io(e),
    })
}

/// Reads `n` elements of `size` bytes chunk by chunk, so a corrupt length meets the end of the
/// file before it can allocate more memory than the file holds.
fn read_vec<T>(
    r: &mut impl Read,
    h: &mut Fnv,
    n: usize,
    size: usize,
    what: &'static str,
    conv: impl Fn(&[u8]) -> T,
) -> Result<Vec<T>, ReplayError> {
    let mut out = Vec::new();
    let mut buf = vec![0u8; CHUNK * size];
    let mut left = n;
    while left > 0 {
        let k = left.min(CHUNK);
        let b = &mut buf[..k * size];
        read_exact(r, b, what)?;
        h.update(b);
        out.reserve_exact(k);
        out.extend(b.chunks_exact(size).map(&conv));
        left -= k;
    }
    Ok(out)
}

/// FNV-1a, 64 bit: a small, dependency-free corruption check (not a cryptographic hash).
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(cap: usize, pushes: usize) -> ReplayBuffer {
        fill(ReplayBuffer::new(3, 2, cap), pushes)
    }

    /// `pushes` transitions into `b`: reward −x and (two-reward buffers) route reward 10x.
    fn fill(mut b: ReplayBuffer, pushes: usize) -> ReplayBuffer {
        for i in 0..pushes {
            let x = i as f32;
            let rew = [-x, 10.0 * x];
            b.push(
                &[x, x + 0.5, -x],
                &[x / 100.0, -0.25],
                &rew[..b.rewards()],
                &[x + 1.0, 0.0, 1.0],
                i % 3 == 0,
            );
        }
        b
    }

    #[test]
    fn a_two_reward_buffer_keeps_the_route_reward_beside_the_reward_everywhere() {
        let b = fill(ReplayBuffer::new(3, 2, 4).with_route_reward(), 10);
        assert_eq!(b.rewards(), 2);
        assert_eq!(b.bytes_per_transition(), 2 * 3 * 2 + 5 * 4);
        assert_eq!(b.rew_route.as_deref(), Some(&[80.0, 90.0, 60.0, 70.0][..]));
        let batch = b.sample(16, &mut Rng::new(2, 0));
        assert_eq!(batch.rew_route.len(), 16);
        for (r, q) in batch.rew.iter().zip(&batch.rew_route) {
            assert_eq!(*q, -10.0 * r);
        }
        assert!(filled(4, 3)
            .sample(2, &mut Rng::new(2, 0))
            .rew_route
            .is_empty());
        let mut bytes = Vec::new();
        b.save(&mut bytes).unwrap();
        let back = ReplayBuffer::load(bytes.as_slice()).unwrap();
        assert_eq!(back, b);
        let mut cut = bytes.clone();
        cut.truncate(bytes.len() - 8 - 4 * 4 - 2);
        assert!(matches!(
            ReplayBuffer::load(cut.as_slice()),
            Err(ReplayError::Truncated("rew_route"))
        ));
    }

    #[test]
    #[should_panic(expected = "replay push: rewards")]
    fn a_two_reward_buffer_refuses_a_transition_with_one_reward() {
        let mut b = ReplayBuffer::new(1, 1, 4).with_route_reward();
        b.push(&[0.0], &[0.0], &[1.0], &[0.0], false);
    }

    #[test]
    fn a_version_1_file_still_reads_as_a_one_reward_buffer() {
        let b = filled(7, 12);
        let mut v2 = Vec::new();
        b.save(&mut v2).unwrap();
        // Version 1: no `rewards` field (bytes 52..60), version 1, its own checksum.
        let mut v1 = v2[..8].to_vec();
        v1.extend(1u32.to_le_bytes());
        v1.extend(&v2[12..52]);
        v1.extend(&v2[60..v2.len() - 8]);
        let mut h = Fnv::new();
        h.update(&v1[8..]);
        v1.extend(h.finish().to_le_bytes());
        assert_eq!(ReplayBuffer::load(v1.as_slice()).unwrap(), b);
        let mut three = v2.clone();
        three[52] = 3;
        let e = ReplayBuffer::load(three.as_slice()).unwrap_err();
        assert!(e.to_string().contains("3 rewards per transition"), "{e}");
    }

    #[test]
    fn the_ring_wraps_around_and_keeps_the_newest() {
        let b = filled(4, 10);
        assert_eq!((b.len(), b.cursor), (4, 2));
        // Slots hold pushes 8, 9, 6, 7.
        assert_eq!(b.rew, [-8.0, -9.0, -6.0, -7.0]);
        assert_eq!(b.obs[0].to_f32(), 8.0);
        assert_eq!(b.done, [0.0, 1.0, 1.0, 0.0]);
        assert_eq!(b.obs.len(), 12);
        assert!(
            b.obs.capacity() <= 12,
            "never grows past capacity: {}",
            b.obs.capacity()
        );
        let partial = filled(100, 3);
        assert_eq!((partial.len(), partial.cursor), (3, 3));
    }

    #[test]
    fn storage_grows_lazily() {
        let b = ReplayBuffer::new(100, 5, 1_000_000);
        assert_eq!(b.obs.capacity(), 0);
        assert_eq!(b.bytes_per_transition(), 2 * 100 * 2 + 7 * 4);
        assert_eq!(b.rewards(), 1);
        let b = filled(1_000_000, 5);
        assert!(b.obs.capacity() < 10_000, "{}", b.obs.capacity());
    }

    #[test]
    fn sampled_batches_have_the_right_shapes_and_consistent_rows() {
        let b = filled(50, 20);
        let mut rng = Rng::new(5, 0);
        let batch = b.sample(64, &mut rng);
        assert_eq!(batch.n, 64);
        assert_eq!(
            (batch.obs.len(), batch.next_obs.len(), batch.act.len()),
            (192, 192, 128)
        );
        assert_eq!((batch.rew.len(), batch.done.len()), (64, 64));
        for j in 0..64 {
            let x = batch.obs[j * 3];
            assert_eq!(batch.rew[j], -x);
            assert_eq!(batch.next_obs[j * 3], x + 1.0);
            assert_eq!(batch.done[j], if (x as usize) % 3 == 0 { 1.0 } else { 0.0 });
        }
        let mut seen: Vec<f32> = batch.rew.clone();
        seen.sort_by(f32::total_cmp);
        seen.dedup();
        assert!(seen.len() > 10, "uniform over the buffer");
    }

    #[test]
    fn save_and_load_round_trip_exactly() {
        let b = filled(7, 12);
        let mut bytes = Vec::new();
        b.save(&mut bytes).unwrap();
        let back = ReplayBuffer::load(bytes.as_slice()).unwrap();
        assert_eq!(back, b);
        let (mut r1, mut r2) = (Rng::new(9, 1), Rng::new(9, 1));
        assert_eq!(back.sample(5, &mut r1), b.sample(5, &mut r2));
        let mut e = Vec::new();
        ReplayBuffer::new(1, 1, 3).save(&mut e).unwrap();
        assert!(ReplayBuffer::load(e.as_slice()).unwrap().is_empty());
    }

    #[test]
    fn truncated_or_corrupt_files_are_rejected() {
        let b = filled(7, 12);
        let mut bytes = Vec::new();
        b.save(&mut bytes).unwrap();
        for cut in [0, 5, 20, bytes.len() / 2, bytes.len() - 1] {
            let e = ReplayBuffer::load(&bytes[..cut]).unwrap_err();
            assert!(matches!(e, ReplayError::Truncated(_)), "cut {cut}: {e}");
            assert!(e.to_string().contains("truncated"));
        }
        let mut flipped = bytes.clone();
        flipped[70] ^= 0x10;
        assert!(matches!(
            ReplayBuffer::load(flipped.as_slice()),
            Err(ReplayError::Corrupt(_))
        ));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert!(matches!(
            ReplayBuffer::load(magic.as_slice()),
            Err(ReplayError::BadMagic)
        ));
        let mut version = bytes.clone();
        version[8] = 9;
        assert!(matches!(
            ReplayBuffer::load(version.as_slice()),
            Err(ReplayError::Version { got: 9, .. })
        ));
        // A huge declared length fails at the end of the data, not in an allocation.
        let mut huge = bytes.clone();
        huge[28..36].copy_from_slice(&(1u64 << 40).to_le_bytes());
        huge[36..44].copy_from_slice(&0u64.to_le_bytes());
        huge[44..52].copy_from_slice(&(1u64 << 40).to_le_bytes());
        assert!(matches!(
            ReplayBuffer::load(huge.as_slice()),
            Err(ReplayError::Truncated("obs"))
        ));
    }
}
