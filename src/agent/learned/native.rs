//! A policy file's actor in plain Rust ([`agdrp_mlp::NativeActor`]): the dense MLP, or the
//! `per-link` actor's two heads with the row split of `agent::torch::per_link` done here on
//! slices, so that on CPU neither kind calls libtorch per decision.

use agdrp_mlp::{Kernel, NativeActor};

/// The actor of a policy file, natively.
#[derive(Clone, Debug)]
pub enum NativeNet {
    Dense(NativeActor),
    /// `[own, block_k] → score_k` for every block, `[own, mean of filled blocks] → rb`.
    PerLink {
        link: NativeActor,
        rb: NativeActor,
        own: usize,
        per_link: usize,
    },
}

impl NativeNet {
    /// Which build of the inner loop runs.
    pub fn kernel(&self) -> Kernel {
        match self {
            NativeNet::Dense(a) => a.kernel(),
            NativeNet::PerLink { link, .. } => link.kernel(),
        }
    }

    /// `n` rows of `obs_dim` → `n` rows of `act_dim` (the dense actor's sizes, or for
    /// `per-link` rows of `own + w·per_link` → `w + 1`, with `w` from the row length).
    pub fn forward(&self, obs: &[f32], n: usize) -> Vec<f32> {
        match self {
            NativeNet::Dense(a) => a.forward(obs, n),
            NativeNet::PerLink {
                link,
                rb,
                own,
                per_link,
            } => {
                let (own, per) = (*own, *per_link);
                let row = obs.len() / n.max(1);
                let w = (row - own) / per;
                let head = own + per;
                let mut li = Vec::with_capacity(n * w * head);
                let mut ri = Vec::with_capacity(n * head);
                let mut sum = vec![0f32; per];
                for x in obs.chunks_exact(row) {
                    let (o, blocks) = x.split_at(own);
                    sum.fill(0.0);
                    let mut filled = 0f32;
                    for b in blocks.chunks_exact(per) {
                        li.extend_from_slice(o);
                        li.extend_from_slice(b);
                        if b[0] > 0.5 {
                            filled += 1.0;
                            for (s, v) in sum.iter_mut().zip(b) {
                                *s += v;
                            }
                        }
                    }
                    ri.extend_from_slice(o);
                    ri.extend(sum.iter().map(|s| s / filled.max(1.0)));
                }
                let scores = link.forward(&li, n * w);
                let rbs = rb.forward(&ri, n);
                let mut y = Vec::with_capacity(n * (w + 1));
                for (s, r) in scores.chunks_exact(w.max(1)).zip(&rbs) {
                    y.extend_from_slice(s);
                    y.push(*r);
                }
                y
            }
        }
    }

    /// The ReLU zero fractions of the dense actor (`None` for `per-link`).
    pub fn relu_zero_fractions(&self, obs: &[f32], n: usize) -> Option<Vec<f64>> {
        match self {
            NativeNet::Dense(a) => Some(a.relu_zero_fractions(obs, n)),
            NativeNet::PerLink { .. } => None,
        }
    }
}
