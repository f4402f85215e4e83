//! The networks of paper §III: ReLU MLPs, the DDPG deterministic actor, the SAC tanh-squashed
//! Gaussian actor, the critic Q(s, a) and the SAC value network V(s).
//!
//! Layers are named `l0`, `l1`, … inside their network's [`nn::Path`] (so a variable is e.g.
//! `l1.weight`); the Gaussian actor has a `trunk` MLP and `mean` / `log_std` heads.
//!
//! Initialisation does not use libtorch's RNG: every weight and bias is drawn from the
//! project's [`Rng`] as U(−1/√fan_in, 1/√fan_in) — the distribution of PyTorch's default
//! `nn.Linear` init — so one seed gives the same networks on CPU and CUDA, whichever threads
//! build agents concurrently. `final_init = Some(b)` draws the output layer from U(−b, b)
//! instead (DDPG: b = 3·10⁻³, Lillicrap et al. 2016 §7).

use super::per_link;
use crate::agent::config::ActorShape;
use crate::model::rng::Rng;
use tch::{nn, Tensor};

/// Bounds of the SAC actor's log standard deviation (Haarnoja et al.'s reference code).
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;
/// Keeps `log(1 − tanh(u)²)` finite where tanh saturates.
pub const SQUASH_EPS: f64 = 1e-6;

/// A linear layer whose weights come from `rng`, U(−bound, bound).
fn linear(
    p: &nn::Path,
    in_dim: usize,
    out_dim: usize,
    bound: Option<f64>,
    rng: &mut Rng,
) -> nn::Linear {
    let b = bound.unwrap_or(1.0 / (in_dim as f64).sqrt());
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.uniform(-b, b) as f32).collect() };
    let w = Tensor::from_slice(&draw(out_dim * in_dim)).view([out_dim as i64, in_dim as i64]);
    let bias = Tensor::from_slice(&draw(out_dim));
    nn::Linear {
        ws: p.var_copy("weight", &w),
        bs: Some(p.var_copy("bias", &bias)),
    }
}

/// A multi-layer perceptron with ReLU after every hidden layer.
#[derive(Debug)]
pub struct Mlp {
    layers: Vec<nn::Linear>,
    in_dim: usize,
    out_dim: usize,
    /// ReLU after the last layer too (a trunk feeding heads).
    relu_last: bool,
}

impl Mlp {
    /// `in_dim → hidden… → out_dim`, linear output.
    pub fn new(
        p: &nn::Path,
        in_dim: usize,
        hidden: &[usize],
        out_dim: usize,
        final_init: Option<f64>,
        rng: &mut Rng,
    ) -> Self {
        let mut dims = vec![in_dim];
        dims.extend_from_slice(hidden);
        dims.push(out_dim);
        let n = dims.len() - 1;
        let layers = (0..n)
            .map(|i| {
                linear(
                    &(p / format!("l{i}")),
                    dims[i],
                    dims[i + 1],
                    if i + 1 == n { final_init } else { None },
                    rng,
                )
            })
            .collect();
        Mlp {
            layers,
            in_dim,
            out_dim,
            relu_last: false,
        }
    }

    /// `in_dim → hidden…`, ReLU after every layer (features for heads).
    pub fn trunk(p: &nn::Path, in_dim: usize, hidden: &[usize], rng: &mut Rng) -> Self {
        assert!(!hidden.is_empty(), "an MLP trunk needs a hidden layer");
        let last = *hidden.last().expect("non-empty");
        let mut m = Mlp::new(p, in_dim, &hidden[..hidden.len() - 1], last, None, rng);
        m.relu_last = true;
        m
    }

    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        let size = x.size();
        assert!(
            size.len() == 2 && size[1] == self.in_dim as i64,
            "MLP input {size:?}, expected [n, {}]",
            self.in_dim
        );
        let n = self.layers.len();
        let mut h = x.shallow_clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = h.linear(&l.ws, l.bs.as_ref());
            if i + 1 < n || self.relu_last {
                h = h.relu();
            }
        }
        h
    }
}

/// DDPG actor μ(s) = tanh(MLP(s)) ∈ [−1, 1]^act_dim; under a `per-link` shape `mlp` is the
/// shared link head and `rb` the RB head (`super::per_link`).
#[derive(Debug)]
pub struct DeterministicActor {
    mlp: Mlp,
    rb: Option<(Mlp, (i64, i64, i64))>,
}

impl DeterministicActor {
    pub fn new(
        p: &nn::Path,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        final_init: Option<f64>,
        rng: &mut Rng,
    ) -> Self {
        DeterministicActor {
            mlp: Mlp::new(p, obs_dim, hidden, act_dim, final_init, rng),
            rb: None,
        }
    }

    /// The actor of `shape`: [`DeterministicActor::new`] when dense; else a link head
    /// (`link.l0…`) and an RB head (`rb.l0…`), each `own + per_link → hidden… → 1`.
    pub fn with_shape(
        p: &nn::Path,
        shape: ActorShape,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        final_init: Option<f64>,
        rng: &mut Rng,
    ) -> Self {
        match per_link::parts(shape) {
            None => Self::new(p, obs_dim, hidden, act_dim, final_init, rng),
            Some(parts) => {
                let head_in = (parts.0 + parts.1) as usize;
                let link = Mlp::new(&(p / "link"), head_in, hidden, 1, final_init, rng);
                let rb = Mlp::new(&(p / "rb"), head_in, hidden, 1, final_init, rng);
                DeterministicActor {
                    mlp: link,
                    rb: Some((rb, parts)),
                }
            }
        }
    }

    /// `[n, obs_dim] → [n, act_dim]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        match &self.rb {
            None => self.mlp.forward(obs).tanh(),
            Some((rb, parts)) => {
                let (l, r) = per_link::split(obs, *parts);
                per_link::join(&self.mlp.forward(&l), &rb.forward(&r), parts.2).tanh()
            }
        }
    }
}

/// The critic Q(s, a): an MLP on the concatenation `[s, a]`, output `[n]`.
#[derive(Debug)]
pub struct Critic {
    mlp: Mlp,
    obs_dim: usize,
    act_dim: usize,
}

impl Critic {
    pub fn new(
        p: &nn::Path,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        final_init: Option<f64>,
        rng: &mut Rng,
    ) -> Self {
        Critic {
            mlp: Mlp::new(p, obs_dim + act_dim, hidden, 1, final_init, rng),
            obs_dim,
            act_dim,
        }
    }
    pub fn forward(&self, obs: &Tensor, act: &Tensor) -> Tensor {
        let (so, sa) = (obs.size(), act.size());
        assert!(
            so.len() == 2
                && sa.len() == 2
                && so[0] == sa[0]
                && so[1] == self.obs_dim as i64
                && sa[1] == self.act_dim as i64,
            "critic input obs {so:?}, act {sa:?}; expected [n, {}], [n, {}]",
            self.obs_dim,
            self.act_dim
        );
        self.mlp
            .forward(&Tensor::cat(&[obs, act], 1))
            .squeeze_dim(1)
    }
}

/// The SAC value network V(s), output `[n]`.
#[derive(Debug)]
pub struct ValueNet {
    mlp: Mlp,
}

impl ValueNet {
    pub fn new(p: &nn::Path, obs_dim: usize, hidden: &[usize], rng: &mut Rng) -> Self {
        ValueNet {
            mlp: Mlp::new(p, obs_dim, hidden, 1, None, rng),
        }
    }
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.mlp.forward(obs).squeeze_dim(1)
    }
}

/// The SAC actor: a = tanh(u), u ~ N(μ(s), σ(s)²), log σ clamped to [−20, 2]. Under a
/// `per-link` shape `trunk`/`mean`/`log_std` are the shared link head's and `rb` is the RB
/// head (`super::per_link`): μ and log σ are put together from both.
#[derive(Debug)]
pub struct GaussianActor {
    trunk: Mlp,
    mean: nn::Linear,
    log_std: nn::Linear,
    act_dim: usize,
    rb: Option<(Box<GaussianActor>, (i64, i64, i64))>,
}

impl GaussianActor {
    pub fn new(
        p: &nn::Path,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        rng: &mut Rng,
    ) -> Self {
        let trunk = Mlp::trunk(&(p / "trunk"), obs_dim, hidden, rng);
        let h = trunk.out_dim();
        let mean = linear(&(p / "mean"), h, act_dim, None, rng);
        let log_std = linear(&(p / "log_std"), h, act_dim, None, rng);
        GaussianActor {
            trunk,
            mean,
            log_std,
            act_dim,
            rb: None,
        }
    }

    /// The actor of `shape`: [`GaussianActor::new`] when dense; else a link head
    /// (`link.trunk.l0…`, `link.mean`, `link.log_std`) and an RB head (`rb.…`), each
    /// `own + per_link → hidden… → 1`.
    pub fn with_shape(
        p: &nn::Path,
        shape: ActorShape,
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        rng: &mut Rng,
    ) -> Self {
        match per_link::parts(shape) {
            None => Self::new(p, obs_dim, hidden, act_dim, rng),
            Some(parts) => {
                let head_in = (parts.0 + parts.1) as usize;
                let link = GaussianActor::new(&(p / "link"), head_in, hidden, 1, rng);
                let rb = GaussianActor::new(&(p / "rb"), head_in, hidden, 1, rng);
                GaussianActor {
                    act_dim: parts.2 as usize + 1,
                    rb: Some((Box::new(rb), parts)),
                    ..link
                }
            }
        }
    }

    fn head_dist(&self, x: &Tensor) -> (Tensor, Tensor) {
        let h = self.trunk.forward(x);
        let mu = h.linear(&self.mean.ws, self.mean.bs.as_ref());
        let log_std = h
            .linear(&self.log_std.ws, self.log_std.bs.as_ref())
            .clamp(LOG_STD_MIN, LOG_STD_MAX);
        (mu, log_std)
    }

    fn head_mean(&self, x: &Tensor) -> Tensor {
        let h = self.trunk.forward(x);
        h.linear(&self.mean.ws, self.mean.bs.as_ref())
    }

    /// (μ, log σ), each `[n, act_dim]`.
    pub fn dist(&self, obs: &Tensor) -> (Tensor, Tensor) {
        match &self.rb {
            None => self.head_dist(obs),
            Some((rb, parts)) => {
                let (l, r) = per_link::split(obs, *parts);
                let (ml, sl) = self.head_dist(&l);
                let (mr, sr) = rb.head_dist(&r);
                (
                    per_link::join(&ml, &mr, parts.2),
                    per_link::join(&sl, &sr, parts.2),
                )
            }
        }
    }

    /// The deterministic action tanh(μ(s)) (the log σ head is not computed: a policy acting
    /// in the server or an evaluation runs only this).
    pub fn deterministic(&self, obs: &Tensor) -> Tensor {
        match &self.rb {
            None => self.head_mean(obs).tanh(),
            Some((rb, parts)) => {
                let (l, r) = per_link::split(obs, *parts);
                per_link::join(&self.head_mean(&l), &rb.head_mean(&r), parts.2).tanh()
            }
        }
    }

    /// A reparameterised sample a = tanh(μ + σ·ε) for standard-normal `eps` `[n, act_dim]`,
    /// and its log-density log π(a|s) `[n]`.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
        let (a, logp) = self.sample_per_component(obs, eps);
        (a, logp.sum_dim_intlist(-1, false, tch::Kind::Float))
    }

    /// [`GaussianActor::sample`] with the log-density per action component `[n, act_dim]`
    /// (their sum is log π(a|s)), for an agent that leaves some components out.
    pub fn sample_per_component(&self, obs: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
        let (mu, log_std) = self.dist(obs);
        assert_eq!(eps.size(), mu.size(), "SAC noise shape");
        let u = &mu + log_std.exp() * eps;
        let a = u.tanh();
        let logp = squashed_log_prob_per_component(eps, &log_std, &a);
        (a, logp)
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
}

/// `log π(a|s) = Σ_i [log N(u_i; μ_i, σ_i) − log(1 − tanh(u_i)² + 10⁻⁶)]` with `a = tanh(u)`,
/// `u = μ + σ·ε`, so `(u − μ)/σ = ε` and `log N = −ε²/2 − log σ − ½ log 2π`. Output `[n]`.
pub fn squashed_log_prob(eps: &Tensor, log_std: &Tensor, a: &Tensor) -> Tensor {
    squashed_log_prob_per_component(eps, log_std, a).sum_dim_intlist(-1, false, tch::Kind::Float)
}

/// The terms of [`squashed_log_prob`] before the sum over components, `[n, act_dim]`.
pub fn squashed_log_prob_per_component(eps: &Tensor, log_std: &Tensor, a: &Tensor) -> Tensor {
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let gauss = eps.square() * -0.5 - log_std - half_log_2pi;
    let correction = (a.square().neg() + (1.0 + SQUASH_EPS)).log();
    gauss - correction
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn vec_of(t: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(t.flatten(0, -1)).expect("f32 tensor")
    }

    #[test]
    fn the_squashed_gaussian_log_prob_matches_the_formula_in_f64() {
        let (eps, log_std) = ([0.3f32, -1.2, 2.0], [-0.5f32, 0.1, -3.0]);
        let mu = [0.2f64, -0.7, 1.5];
        let e = Tensor::from_slice(&eps).view([3, 1]);
        let ls = Tensor::from_slice(&log_std).view([3, 1]);
        let u: Vec<f64> = (0..3)
            .map(|i| mu[i] + (log_std[i] as f64).exp() * eps[i] as f64)
            .collect();
        let a =
            Tensor::from_slice(&u.iter().map(|u| u.tanh() as f32).collect::<Vec<_>>()).view([3, 1]);
        let got = vec_of(&squashed_log_prob(&e, &ls, &a));
        for i in 0..3 {
            let s = (log_std[i] as f64).exp();
            let normal = -((u[i] - mu[i]) / s).powi(2) / 2.0
                - s.ln()
                - 0.5 * (2.0 * std::f64::consts::PI).ln();
            let want = normal - (1.0 - u[i].tanh().powi(2) + 1e-6).ln();
            assert!(
                (got[i] as f64 - want).abs() < 1e-4,
                "row {i}: {} vs {want}",
                got[i]
            );
        }
    }

    #[test]
    fn the_squashed_density_integrates_to_one_over_the_action_interval() {
        // 1-D check of the change of variables: ∫ π(a) da over (−1, 1) ≈ 1 (midpoint rule in
        // u-space would be circular; integrate in a directly).
        let (mu, ls) = (0.4f64, -0.3f64);
        let n = 200_000;
        let s = ls.exp();
        let a: Vec<f64> = (0..n)
            .map(|i| -1.0 + (i as f64 + 0.5) * 2.0 / n as f64)
            .collect();
        let eps: Vec<f32> = a.iter().map(|a| ((a.atanh() - mu) / s) as f32).collect();
        let t_eps = Tensor::from_slice(&eps).view([n as i64, 1]);
        let t_ls = Tensor::full([n as i64, 1], ls, (Kind::Float, Device::Cpu));
        let t_a = Tensor::from_slice(&a.iter().map(|&x| x as f32).collect::<Vec<_>>())
            .view([n as i64, 1]);
        let lp = vec_of(&squashed_log_prob(&t_eps, &t_ls, &t_a));
        let integral: f64 = lp.iter().map(|&l| (l as f64).exp() * 2.0 / n as f64).sum();
        assert!((integral - 1.0).abs() < 2e-3, "∫π = {integral}");
    }

    #[test]
    fn actions_stay_in_the_unit_box_with_the_right_shape() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut rng = Rng::new(1, 0);
        let g = GaussianActor::new(&vs.root(), 3, &[8], 2, &mut rng);
        let d = DeterministicActor::new(&(vs.root() / "det"), 3, &[8, 8], 2, None, &mut rng);
        let obs = Tensor::from_slice(
            &(0..30)
                .map(|i| (i as f32 - 15.0) * 10.0)
                .collect::<Vec<_>>(),
        )
        .view([10, 3]);
        let eps = Tensor::from_slice(
            &(0..20)
                .map(|_| 5.0 * rng.normal() as f32)
                .collect::<Vec<_>>(),
        )
        .view([10, 2]);
        let (a, lp) = g.sample(&obs, &eps);
        assert_eq!((a.size(), lp.size()), (vec![10, 2], vec![10]));
        for t in [a, g.deterministic(&obs), d.forward(&obs)] {
            assert_eq!(t.size(), [10, 2]);
            assert!(vec_of(&t).iter().all(|x| (-1.0..=1.0).contains(x)));
        }
        assert!(vec_of(&lp).iter().all(|x| x.is_finite()));
        let vars = vs.variables();
        assert!(
            vars.contains_key("trunk.l0.weight")
                && vars.contains_key("log_std.bias")
                && vars.contains_key("det.l2.weight")
        );
    }

    #[test]
    #[should_panic(expected = "critic input")]
    fn a_critic_rejects_a_mis_shaped_action() {
        let vs = nn::VarStore::new(Device::Cpu);
        let c = Critic::new(&vs.root(), 3, 2, &[4], None, &mut Rng::new(0, 0));
        let _ = c.forward(
            &Tensor::zeros([5, 3], (Kind::Float, Device::Cpu)),
            &Tensor::zeros([5, 3], (Kind::Float, Device::Cpu)),
        );
    }
}
