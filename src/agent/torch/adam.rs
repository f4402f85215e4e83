//! Adam (Kingma & Ba 2015) with its state in the open, so an exact `--resume` can save it.
//!
//! libtorch's optimisers keep their moments out of reach of `tch`, so this is the textbook
//! algorithm written with tensor ops under `no_grad`, on the parameters' device:
//! ```text
//! g ← g · min(1, c / (‖g‖₂ + 10⁻⁶))       (optional global-norm clipping over this optimiser)
//! m ← β₁m + (1 − β₁)g,  v ← β₂v + (1 − β₂)g²,  t ← t + 1
//! p ← p − lr/(1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε)      β₁ = 0.9, β₂ = 0.999, ε = 10⁻⁸
//! ```
//! (PyTorch's `torch.optim.Adam` update). Gradients come from `Tensor::run_backward` on the
//! optimiser's own parameters only, so one loss never leaves gradients in another network's
//! `.grad` and no zeroing is needed.
//!
//! State: the moments `m`, `v` per parameter (named by the parameter) and the step count `t`,
//! an exact `u64` kept outside the tensors; [`super::encode_counter`] stores it as four 16-bit
//! limbs in an f32 array (each limb exact in f32).

use tch::Tensor;

pub const BETA1: f64 = 0.9;
pub const BETA2: f64 = 0.999;
pub const EPS: f64 = 1e-8;

/// Adam over a fixed list of named parameters.
#[derive(Debug)]
pub struct Adam {
    names: Vec<String>,
    params: Vec<Tensor>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    lr: f64,
    clip: Option<f64>,
}

impl Adam {
    /// An optimiser for `params` (name, variable); moments start at zero.
    pub fn new(params: Vec<(String, Tensor)>, lr: f64, clip: Option<f64>) -> Self {
        let (names, params): (Vec<_>, Vec<_>) = params.into_iter().unzip();
        let zeros = |p: &Tensor| p.zeros_like().detach();
        let m = params.iter().map(zeros).collect();
        let v = params.iter().map(zeros).collect();
        Adam {
            names,
            params,
            m,
            v,
            step: 0,
            lr,
            clip,
        }
    }

    /// Steps taken so far.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    pub fn set_step_count(&mut self, t: u64) {
        self.step = t;
    }

    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// Gradients of `loss` with respect to this optimiser's parameters.
    pub fn grads(&self, loss: &Tensor) -> Vec<Tensor> {
        Tensor::f_run_backward(&[loss], &self.params, false, false)
            .expect("backward through a scalar loss")
    }

    /// One Adam step along `grads` (in parameter order).
    pub fn apply(&mut self, grads: &[Tensor]) {
        assert_eq!(grads.len(), self.params.len(), "one gradient per parameter");
        tch::no_grad(|| {
            let clipped;
            let grads = match self.clip {
                None => grads,
                Some(c) => {
                    let norms: Vec<Tensor> = grads.iter().map(|g| g.norm()).collect();
                    let total = Tensor::stack(&norms, 0).norm();
                    let coef = ((total + 1e-6).reciprocal() * c).clamp_max(1.0);
                    clipped = grads.iter().map(|g| g * &coef).collect::<Vec<_>>();
                    &clipped[..]
                }
            };
            self.step += 1;
            let t = self.step as f64;
            let step_size = self.lr / (1.0 - BETA1.powf(t));
            let bc2_sqrt = (1.0 - BETA2.powf(t)).sqrt();
            for (((p, m), v), g) in self
                .params
                .iter_mut()
                .zip(&mut self.m)
                .zip(&mut self.v)
                .zip(grads)
            {
                let _ = m.lerp_(g, 1.0 - BETA1);
                let _ = v.g_mul_scalar_(BETA2);
                let _ = v.addcmul_(&(g * (1.0 - BETA2)), g);
                // p += m / d with d = −(√v/√(1 − β₂ᵗ) + ε)/step_size: the update above, in
                // four passes over memory.
                let mut d = v.sqrt();
                let _ = d.g_mul_scalar_(-1.0 / (bc2_sqrt * step_size));
                let _ = d.g_add_scalar_(-EPS / step_size);
                let _ = p.addcdiv_(m, &d);
            }
        });
    }

    /// `grads` then `apply`: one step minimising `loss`. Returns the loss value.
    pub fn minimize(&mut self, loss: &Tensor) -> f64 {
        let g = self.grads(loss);
        self.apply(&g);
        loss.double_value(&[])
    }

    /// The moment tensors, named `<prefix>.m.<param>` and `<prefix>.v.<param>` (shallow
    /// clones: writing into them restores the optimiser).
    pub fn state_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.names.len());
        for (n, m) in self.names.iter().zip(&self.m) {
            out.push((format!("{prefix}.m.{n}"), m.shallow_clone()));
        }
        for (n, v) in self.names.iter().zip(&self.v) {
            out.push((format!("{prefix}.v.{n}"), v.shallow_clone()));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn var(xs: &[f32]) -> Tensor {
        Tensor::from_slice(xs).set_requires_grad(true)
    }

    #[test]
    fn adam_matches_the_reference_update_computed_by_hand() {
        let p = var(&[1.0, -2.0]);
        let mut opt = Adam::new(vec![("p".into(), p.shallow_clone())], 0.1, None);
        // loss = Σ p² → g = 2p.
        let (mut pr, mut m, mut v) = ([1.0f64, -2.0], [0.0f64; 2], [0.0f64; 2]);
        for t in 1..=3 {
            let loss = p.square().sum(Kind::Float);
            opt.minimize(&loss);
            for i in 0..2 {
                let g = 2.0 * pr[i];
                m[i] = BETA1 * m[i] + (1.0 - BETA1) * g;
                v[i] = BETA2 * v[i] + (1.0 - BETA2) * g * g;
                let mh = m[i] / (1.0 - BETA1.powi(t));
                let vh = v[i] / (1.0 - BETA2.powi(t));
                pr[i] -= 0.1 * mh / (vh.sqrt() + EPS);
            }
        }
        let got = Vec::<f32>::try_from(&p).unwrap();
        for i in 0..2 {
            assert!((got[i] as f64 - pr[i]).abs() < 1e-5, "{got:?} vs {pr:?}");
        }
        assert_eq!(opt.step_count(), 3);
        let names: Vec<String> = opt
            .state_tensors("adam.x")
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(names, ["adam.x.m.p", "adam.x.v.p"]);
    }

    #[test]
    fn clipping_bounds_the_global_gradient_norm() {
        let p = var(&[0.0, 0.0]);
        let q = var(&[0.0]);
        let mut opt = Adam::new(
            vec![
                ("p".into(), p.shallow_clone()),
                ("q".into(), q.shallow_clone()),
            ],
            1.0,
            Some(0.5),
        );
        let g = [
            Tensor::from_slice(&[3.0f32, 0.0]),
            Tensor::from_slice(&[4.0f32]),
        ];
        opt.apply(&g);
        // The first moment holds (1 − β₁)·g_clipped; ‖g_clipped‖ = 0.5.
        let st = opt.state_tensors("a");
        let m: Vec<f32> = [&st[0].1, &st[1].1]
            .iter()
            .flat_map(|t| Vec::<f32>::try_from(*t).unwrap())
            .collect();
        let norm = (m.iter().map(|x| (*x as f64).powi(2)).sum::<f64>()).sqrt() / (1.0 - BETA1);
        assert!((norm - 0.5).abs() < 1e-5, "{norm}");
        assert_eq!(p.device(), Device::Cpu);
    }
}
