//! Deterministic random numbers owned by the project.
//!
//! Reproducibility is a feature: the same scenario and seed must give the same trajectory on
//! every machine and every release. Depending on an external RNG crate would tie trajectories to
//! that crate's stream definitions, which change across major versions, so the model uses two
//! small, well-known generators defined here:
//! - [`Rng`], xoshiro256++ seeded by SplitMix64, for sequential draws (fleet, random scheduler);
//! - [`counter_normal`], a stateless counter-based draw keyed by (seed, stream, a, b), so that the
//!   BS estimator's noise for link `l` at slot `t` is the same whether or not a policy looked at
//!   the estimate — analytic and learned policies then see identical worlds for one seed.

/// SplitMix64 step: the standard seeding and hashing mixer.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// xoshiro256++: fast, small state, good statistical quality.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// Seeds the generator; distinct `stream`s give independent sequences for one seed.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut z = seed ^ splitmix64(stream.wrapping_add(0xA076_1D64_78BD_642F));
        let mut s = [0u64; 4];
        for w in &mut s {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            *w = splitmix64(z);
        }
        Rng { s }
    }

    /// The full generator state, for checkpoints (restore with [`Rng::from_state`]).
    pub fn state(&self) -> [u64; 4] {
        self.s
    }

    /// Restores a generator saved with [`Rng::state`]; the all-zero state (which xoshiro
    /// cannot leave) is replaced by a seeded one.
    pub fn from_state(s: [u64; 4]) -> Self {
        if s == [0; 4] {
            return Rng::new(0, 0);
        }
        Rng { s }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let result = (self.s[0].wrapping_add(self.s[3]))
            .rotate_left(23)
            .wrapping_add(self.s[0]);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform integer in 0..n (n > 0), by Lemire's multiply-shift (bias < 2⁻³² for small n).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        ((self.next_u64() >> 32).wrapping_mul(n as u64) >> 32) as usize
    }

    /// A standard normal draw (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        box_muller(self.next_u64(), self.next_u64())
    }
}

#[inline]
fn unit_f64(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[inline]
fn box_muller(a: u64, b: u64) -> f64 {
    // u1 in (0, 1] so ln is finite.
    let u1 = 1.0 - unit_f64(a);
    let u2 = unit_f64(b);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A standard normal draw that depends only on its key: the same key always gives the same value.
#[inline]
pub fn counter_normal(seed: u64, stream: u64, a: u64, b: u64) -> f64 {
    let k = splitmix64(seed ^ splitmix64(stream ^ splitmix64(a ^ splitmix64(b))));
    box_muller(k, splitmix64(k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_stream() {
        let mut a = Rng::new(42, 1);
        let mut b = Rng::new(42, 1);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut c = Rng::new(42, 2);
        assert_ne!(Rng::new(42, 1).next_u64(), c.next_u64());
    }

    #[test]
    fn uniform_draws_stay_in_range_and_below_is_unbiased_enough() {
        let mut r = Rng::new(7, 0);
        let mut counts = [0usize; 5];
        for _ in 0..50_000 {
            let x = r.uniform(5.0, 10.0);
            assert!((5.0..10.0).contains(&x));
            counts[r.below(5)] += 1;
        }
        for c in counts {
            assert!((9_000..11_000).contains(&c), "{counts:?}");
        }
    }

    #[test]
    fn normal_draws_have_zero_mean_and_unit_variance() {
        let mut r = Rng::new(3, 0);
        let n = 100_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.03, "var {var}");
        let c: Vec<f64> = (0..n as u64).map(|i| counter_normal(1, 2, i, 9)).collect();
        let cm = c.iter().sum::<f64>() / n as f64;
        let cv = c.iter().map(|x| (x - cm).powi(2)).sum::<f64>() / n as f64;
        assert!(cm.abs() < 0.02 && (cv - 1.0).abs() < 0.03, "{cm} {cv}");
        assert_eq!(counter_normal(1, 2, 3, 4), counter_normal(1, 2, 3, 4));
        assert!(c.iter().all(|x| x.is_finite()));
    }
}
