//! agdrp's actor forward pass in plain Rust, for inference on CPU.
//!
//! A crate of its own so that it is compiled optimised in every profile
//! (`[profile.dev.package.agdrp-mlp]` in the workspace's Cargo.toml): the tests, which build
//! agdrp unoptimised, run the same loop the release binary does at its speed.
//!
//! A policy acting in the server or an evaluation only ever runs `tanh(MLP(s))` (DDPG) or
//! `tanh(μ(s))` (SAC, the trunk and the mean head). Through libtorch one row of the paper's
//! SAC actor costs ~70 µs on this project's CPUs: the per-call overhead of building tensors,
//! and a GEMV that reads the 1024 × 512 layer's 2 MB from L3 for every decision
//! (agdrp's docs/BENCHMARKS.md, "One decision"). This crate stores each layer input-major
//! (`[in][out]`) and computes it as the bias plus one scaled weight row per *nonzero* input:
//! the ReLU before the wide layer zeroes most of its inputs (78% on the benchmark's rows of
//! the shipped `paper` policy), and the weights of a zero input are never read.
//!
//! Two properties follow from the loop's shape, and are tested:
//! - **a row's result does not depend on its batch**: each output is summed over the inputs in
//!   index order whatever else is in the batch (rows are tiled only to reuse a weight row
//!   from L1), so the server batching concurrent next hops and the simulator batching a slot's
//!   CVs give a CV the bits it would get alone;
//! - **the vector width does not change a bit**: the x86-64 build of the same loop with AVX2
//!   does the same multiplies and adds in the same order as the portable SSE2 one (Rust never
//!   fuses them into FMAs).
//!
//! The results are not bit-identical to libtorch's, whose kernels sum in other orders: they
//! agree to float rounding (agdrp's `agent::learned` tests: within 10⁻⁵ on random actors, and
//! the shipped policy plays the same episodes).

/// One dense layer, weights stored input-major.
#[derive(Clone, Debug)]
struct Dense {
    inp: usize,
    out: usize,
    /// `wt[i * out + o]` = PyTorch's `weight[o][i]`.
    wt: Vec<f32>,
    bias: Vec<f32>,
}

/// Rows computed together, so that a weight row read once from L3 serves them all from L1
/// (8 rows × 512 outputs × 4 B = 16 KB of outputs, within a 32 KB L1).
const TILE: usize = 8;

/// Which build of the inner loop runs (chosen once, at construction).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Whatever the target's baseline vector unit is (SSE2 on x86-64, NEON on aarch64).
    Portable,
    /// x86-64 with AVX2 (detected at run time).
    Avx2,
}

impl Kernel {
    /// The fastest build this CPU runs.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Kernel::Avx2;
        }
        Kernel::Portable
    }
}

/// `tanh(L_k(relu(… relu(L_0(x)))))`: the deterministic action of either actor.
#[derive(Clone, Debug)]
pub struct NativeActor {
    layers: Vec<Dense>,
    kernel: Kernel,
}

impl NativeActor {
    /// Builds the actor from its linear layers in order, each `(weight [out, in] row-major
    /// as PyTorch stores it, bias [out])`. ReLU follows every layer but the last, tanh the
    /// last. Refuses layers whose sizes do not chain.
    pub fn new(layers: &[(&[usize], &[f32], &[f32])]) -> Result<Self, String> {
        if layers.is_empty() {
            return Err("an actor needs at least one layer".into());
        }
        let mut dense = Vec::with_capacity(layers.len());
        for (k, (shape, w, b)) in layers.iter().enumerate() {
            let &[out, inp] = *shape else {
                return Err(format!(
                    "layer {k}: weight shape {shape:?} is not [out, in]"
                ));
            };
            if w.len() != out * inp || b.len() != out {
                return Err(format!(
                    "layer {k}: {} weights and {} biases for [{out}, {inp}]",
                    w.len(),
                    b.len()
                ));
            }
            if let Some(prev) = dense.last().map(|d: &Dense| d.out) {
                if prev != inp {
                    return Err(format!(
                        "layer {k} takes {inp} inputs, layer {} gives {prev}",
                        k - 1
                    ));
                }
            }
            let mut wt = vec![0f32; out * inp];
            for o in 0..out {
                for i in 0..inp {
                    wt[i * out + o] = w[o * inp + i];
                }
            }
            dense.push(Dense {
                inp,
                out,
                wt,
                bias: b.to_vec(),
            });
        }
        Ok(NativeActor {
            layers: dense,
            kernel: Kernel::detect(),
        })
    }

    /// The same actor run by another build of the loop (tests, benchmarks). `Avx2` on a CPU
    /// without it falls back to `Portable`.
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = match kernel {
            Kernel::Avx2 if Kernel::detect() != Kernel::Avx2 => Kernel::Portable,
            k => k,
        };
        self
    }

    /// The build of the loop in use.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    pub fn in_dim(&self) -> usize {
        self.layers[0].inp
    }

    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }

    /// `n` rows of `[n, in_dim]` (row-major) → `[n, out_dim]` row-major, each in [−1, 1].
    pub fn forward(&self, x: &[f32], n: usize) -> Vec<f32> {
        assert_eq!(x.len(), n * self.in_dim(), "actor input for {n} rows");
        let mut y = vec![0f32; n * self.out_dim()];
        match self.kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `kernel` is `Avx2` only when `Kernel::detect` found AVX2 on this CPU
            // (`new` and `with_kernel` both check).
            Kernel::Avx2 => unsafe { forward_avx2(&self.layers, x, n, &mut y) },
            _ => forward_rows(&self.layers, x, n, &mut y, |_, _| {}),
        }
        y
    }

    /// For each hidden layer, the fraction of its ReLU outputs that are zero on these rows:
    /// the share of the next layer's weights [`Self::forward`] never reads (benchmarks).
    pub fn relu_zero_fractions(&self, x: &[f32], n: usize) -> Vec<f64> {
        assert_eq!(x.len(), n * self.in_dim(), "actor input for {n} rows");
        let hidden = self.layers.len() - 1;
        let mut zeros = vec![0usize; hidden];
        let mut y = vec![0f32; n * self.out_dim()];
        forward_rows(&self.layers, x, n, &mut y, |k, h| {
            zeros[k] += h.iter().filter(|v| **v == 0.0).count();
        });
        zeros
            .iter()
            .zip(&self.layers)
            .map(|(z, d)| *z as f64 / (n * d.out) as f64)
            .collect()
    }
}

/// [`forward_rows`] compiled for AVX2.
///
/// # Safety
/// The CPU must have AVX2 (an `unsafe fn`, not a safe `#[target_feature]` one, so that the
/// crate builds on Rust 1.85, its `rust-version`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn forward_avx2(layers: &[Dense], x: &[f32], n: usize, y: &mut [f32]) {
    forward_rows(layers, x, n, y, |_, _| {})
}

/// The whole actor over `n` rows, a tile of [`TILE`] rows at a time; `hidden(k, h)` sees each
/// tile's ReLU outputs of hidden layer `k`.
#[inline(always)]
fn forward_rows(
    layers: &[Dense],
    x: &[f32],
    n: usize,
    y: &mut [f32],
    mut hidden: impl FnMut(usize, &[f32]),
) {
    let (inp, out) = (layers[0].inp, layers[layers.len() - 1].out);
    let width = layers.iter().map(|d| d.out).max().unwrap_or(0).max(inp);
    // Scratch for one tile; a single row (one decision) needs only one row's worth.
    let rows = TILE.min(n);
    let mut a = vec![0f32; rows * width];
    let mut b = vec![0f32; rows * width];
    for start in (0..n).step_by(TILE) {
        let r = TILE.min(n - start);
        a[..r * inp].copy_from_slice(&x[start * inp..(start + r) * inp]);
        for (k, d) in layers.iter().enumerate() {
            dense_rows(d, &a[..r * d.inp], &mut b[..r * d.out], r);
            if k + 1 < layers.len() {
                for v in &mut b[..r * d.out] {
                    *v = v.max(0.0);
                }
                hidden(k, &b[..r * d.out]);
            } else {
                for v in &mut b[..r * d.out] {
                    *v = v.tanh();
                }
            }
            std::mem::swap(&mut a, &mut b);
        }
        y[start * out..(start + r) * out].copy_from_slice(&a[..r * out]);
    }
}

/// `y[k] = bias + Σ_i x[k][i] · wt[i]` for `r` rows, zero inputs skipped, `i` ascending.
#[inline(always)]
fn dense_rows(d: &Dense, x: &[f32], y: &mut [f32], r: usize) {
    for row in y.chunks_exact_mut(d.out).take(r) {
        row.copy_from_slice(&d.bias);
    }
    for (i, w) in d.wt.chunks_exact(d.out).enumerate() {
        for (k, row) in y.chunks_exact_mut(d.out).take(r).enumerate() {
            let xi = x[k * d.inp + i];
            if xi != 0.0 {
                for (yo, wo) in row.iter_mut().zip(w) {
                    *yo += xi * wo;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A small deterministic generator (xorshift64*), uniform in [lo, hi).
    struct Rng(u64);
    impl Rng {
        fn new(seed: u64, stream: u64) -> Self {
            Rng((seed ^ (stream << 32)).wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let u = (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
            lo + (hi - lo) * u
        }
    }

    /// A random actor `dims[0] → … → dims[last]`, PyTorch layout.
    fn random_layers(dims: &[usize], seed: u64) -> Vec<(Vec<usize>, Vec<f32>, Vec<f32>)> {
        let mut rng = Rng::new(seed, 0);
        dims.windows(2)
            .map(|p| {
                let (i, o) = (p[0], p[1]);
                let b = 1.0 / (i as f64).sqrt();
                let mut draw =
                    |n: usize| -> Vec<f32> { (0..n).map(|_| rng.uniform(-b, b) as f32).collect() };
                (vec![o, i], draw(o * i), draw(o))
            })
            .collect()
    }

    fn actor(layers: &[(Vec<usize>, Vec<f32>, Vec<f32>)]) -> NativeActor {
        let refs: Vec<(&[usize], &[f32], &[f32])> = layers
            .iter()
            .map(|(s, w, b)| (s.as_slice(), w.as_slice(), b.as_slice()))
            .collect();
        NativeActor::new(&refs).expect("valid layers")
    }

    #[test]
    fn a_two_layer_actor_computes_tanh_of_the_relu_network() {
        // l0: [[1, -1], [2, 0]] x + [0, -1]; l1: [[1, 1]] h + [0.5].
        let layers = vec![
            (vec![2, 2], vec![1.0, -1.0, 2.0, 0.0], vec![0.0, -1.0]),
            (vec![1, 2], vec![1.0, 1.0], vec![0.5]),
        ];
        let a = actor(&layers);
        let y = a.forward(&[0.25, 1.0, 1.0, 0.5], 2);
        // Row 0: h = relu([-0.75, -0.5]) = 0 → tanh(0.5). Row 1: h = relu([0.5, 1]) → tanh(2).
        assert_eq!(y, vec![0.5f32.tanh(), 2.0f32.tanh()]);
        // Two of the four hidden outputs are zero.
        assert_eq!(a.relu_zero_fractions(&[0.25, 1.0, 1.0, 0.5], 2), vec![0.5]);
    }

    #[test]
    fn layers_that_do_not_chain_are_refused_with_their_sizes() {
        let mut layers = random_layers(&[3, 4, 2], 1);
        layers[1] = (vec![2, 5], vec![0.0; 10], vec![0.0; 2]);
        let refs: Vec<(&[usize], &[f32], &[f32])> = layers
            .iter()
            .map(|(s, w, b)| (s.as_slice(), w.as_slice(), b.as_slice()))
            .collect();
        let e = NativeActor::new(&refs).unwrap_err();
        assert!(e.contains("layer 1 takes 5 inputs, layer 0 gives 4"), "{e}");
        let e = NativeActor::new(&[(&[2, 2], &[0.0; 3], &[0.0; 2])]).unwrap_err();
        assert!(e.contains("3 weights and 2 biases"), "{e}");
        assert!(NativeActor::new(&[]).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// The server and the simulator batch rows; a row must not see its neighbours.
        #[test]
        fn a_rows_action_is_the_same_bits_alone_or_in_any_batch(
            seed in 0u64..1000, n in 1usize..20, hidden in 1usize..70,
        ) {
            let a = actor(&random_layers(&[7, hidden, hidden / 2 + 1, 5], seed));
            let mut rng = Rng::new(seed, 1);
            let x: Vec<f32> = (0..n * 7).map(|_| rng.uniform(-2.0, 2.0) as f32).collect();
            let batch = a.forward(&x, n);
            for r in 0..n {
                let alone = a.forward(&x[r * 7..(r + 1) * 7], 1);
                prop_assert_eq!(&batch[r * 5..(r + 1) * 5], alone.as_slice());
            }
            prop_assert!(batch.iter().all(|v| v.abs() <= 1.0));
        }

        /// AVX2 and the portable loop do the same arithmetic in the same order.
        #[test]
        fn the_avx2_and_portable_loops_give_the_same_bits(seed in 0u64..1000, n in 1usize..12) {
            let a = actor(&random_layers(&[30, 96, 40, 5], seed));
            let mut rng = Rng::new(seed, 2);
            let x: Vec<f32> = (0..n * 30).map(|_| rng.uniform(-3.0, 3.0) as f32).collect();
            let fast = a.clone().with_kernel(Kernel::Avx2).forward(&x, n);
            let portable = a.with_kernel(Kernel::Portable).forward(&x, n);
            prop_assert_eq!(fast, portable);
        }
    }
}
