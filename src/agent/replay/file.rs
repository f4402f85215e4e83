//! The replay buffer's file: [`ReplayBuffer::save`] and [`ReplayBuffer::load`] in the
//! versioned, checksummed format the parent module's header describes.

use super::{ReplayBuffer, ReplayError, CHUNK, MAGIC, REPLAY_FORMAT_VERSION};
use half::f16;
use std::io::{self, Read, Write};

impl ReplayBuffer {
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
pub(super) struct Fnv(u64);

impl Fnv {
    pub(super) fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    pub(super) fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    pub(super) fn finish(&self) -> u64 {
        self.0
    }
}
