//! DDPG exploration noise (Lillicrap et al. 2016, §3 and §7): Gaussian or Ornstein–Uhlenbeck.
//!
//! DDPG's actor is deterministic, so exploration adds noise to μ(s). The OU process
//! `x ← x + θ(0 − x)·dt + σ·√dt·N(0, 1)` is temporally correlated, which suits physical
//! control; the Gaussian alternative is i.i.d. N(0, σ²). There is one independent process per
//! *row* (one per vehicle in the per-vehicle encoding), keyed by the row's index, so a vehicle's
//! noise stays correlated over its own decisions whichever other vehicles act in a slot.
//! Pure Rust; every draw comes from the caller's [`Rng`], and [`NoiseProcess::state`] /
//! [`NoiseProcess::from_state`] let a checkpoint resume the processes exactly.

use super::config::{NoiseConfig, NoiseKind};
use super::AgentError;
use crate::model::rng::Rng;

/// Per-row exploration noise built from a [`NoiseConfig`].
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseProcess {
    cfg: NoiseConfig,
    /// Action components per row (0 until the first sample).
    act_dim: usize,
    /// OU state, row-major `[rows, act_dim]` (always empty for Gaussian noise).
    x: Vec<f32>,
}

impl NoiseProcess {
    /// A process with every OU state at 0.
    pub fn new(cfg: &NoiseConfig) -> Self {
        NoiseProcess {
            cfg: cfg.clone(),
            act_dim: 0,
            x: Vec::new(),
        }
    }

    /// The configuration this process was built from.
    pub fn config(&self) -> &NoiseConfig {
        &self.cfg
    }

    /// Noise for `rows` (distinct row indices), row-major `[rows.len(), act_dim]`. Draws
    /// `rows.len()·act_dim` normals from `rng`, row by row in the order given. OU states grow
    /// to cover the largest row; a change of `act_dim` resets every state.
    pub fn sample(&mut self, rows: &[usize], act_dim: usize, rng: &mut Rng) -> Vec<f32> {
        let mut out = Vec::with_capacity(rows.len() * act_dim);
        let sigma = self.cfg.sigma;
        match self.cfg.kind {
            NoiseKind::Gaussian => {
                out.extend((0..rows.len() * act_dim).map(|_| (sigma * rng.normal()) as f32));
            }
            NoiseKind::Ou => {
                if act_dim != self.act_dim {
                    self.act_dim = act_dim;
                    self.x.clear();
                }
                let (theta, dt) = (self.cfg.theta, self.cfg.dt);
                let scale = sigma * dt.sqrt();
                for &r in rows {
                    if self.x.len() < (r + 1) * act_dim {
                        self.x.resize((r + 1) * act_dim, 0.0);
                    }
                    for x in &mut self.x[r * act_dim..(r + 1) * act_dim] {
                        let xv = *x as f64;
                        *x = (xv - theta * xv * dt + scale * rng.normal()) as f32;
                        out.push(*x);
                    }
                }
            }
        }
        out
    }

    /// Restarts row `i`'s process at 0 (e.g. when its vehicle leaves and the row is reused).
    pub fn reset_row(&mut self, i: usize) {
        let d = self.act_dim;
        if let Some(row) = self.x.get_mut(i * d..(i + 1) * d) {
            row.fill(0.0);
        }
    }

    /// Restarts every process at 0 (start of an episode).
    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }

    /// Action components per row the OU state is laid out for (0 before the first sample).
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The OU states for a checkpoint, row-major `[rows, act_dim]` (empty for Gaussian noise
    /// or before the first sample). Restore with [`NoiseProcess::from_state`].
    pub fn state(&self) -> Vec<f32> {
        self.x.clone()
    }

    /// Restores a process saved with [`NoiseProcess::state`]; `act_dim` is the agent's action
    /// size. Malformed data (not whole rows, non-finite values, state for Gaussian noise) is an
    /// error.
    pub fn from_state(
        cfg: &NoiseConfig,
        act_dim: usize,
        state: Vec<f32>,
    ) -> Result<Self, AgentError> {
        let bad = |why: String| AgentError::Config(format!("noise state: {why}"));
        if cfg.kind == NoiseKind::Gaussian && !state.is_empty() {
            return Err(bad(format!(
                "Gaussian noise has no state, got {} values",
                state.len()
            )));
        }
        if !state.is_empty() && (act_dim == 0 || state.len() % act_dim != 0) {
            return Err(bad(format!(
                "{} values are not whole rows of {act_dim}",
                state.len()
            )));
        }
        if let Some(v) = state.iter().find(|v| !v.is_finite()) {
            return Err(bad(format!("non-finite value {v}")));
        }
        Ok(NoiseProcess {
            cfg: cfg.clone(),
            act_dim,
            x: state,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ou(sigma: f64) -> NoiseConfig {
        NoiseConfig {
            kind: NoiseKind::Ou,
            sigma,
            theta: 0.15,
            dt: 1.0,
        }
    }

    #[test]
    fn ou_noise_reverts_to_zero_without_driving_noise() {
        let mut p = NoiseProcess::from_state(&ou(0.0), 2, vec![1.0, -2.0]).unwrap();
        let mut rng = Rng::new(1, 0);
        for _ in 0..100 {
            p.sample(&[0], 2, &mut rng);
        }
        let x = p.state();
        // x_k = x_0 (1 − θ)^k.
        let want = 0.85f64.powi(100);
        assert!(
            (x[0] as f64 - want).abs() < 1e-6 && (x[1] as f64 + 2.0 * want).abs() < 1e-6,
            "{x:?}"
        );
    }

    #[test]
    fn ou_noise_is_correlated_with_the_stationary_variance() {
        let cfg = ou(0.2);
        let mut p = NoiseProcess::new(&cfg);
        let mut rng = Rng::new(2, 0);
        let xs: Vec<f64> = (0..100_000)
            .map(|_| p.sample(&[3], 1, &mut rng)[0] as f64)
            .collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        // Discrete AR(1) with a = 1 − θ: Var = σ² / (1 − a²).
        let a: f64 = 0.85;
        let want = 0.04 / (1.0 - a * a);
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var / want - 1.0).abs() < 0.05, "var {var} vs {want}");
        let lag1 = xs
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (xs.len() - 1) as f64
            / var;
        assert!((lag1 - a).abs() < 0.02, "lag-1 correlation {lag1}");
        assert_eq!(p.state().len(), 4, "state grows to cover row 3");
    }

    #[test]
    fn gaussian_noise_has_variance_sigma_squared_and_no_state() {
        let cfg = NoiseConfig {
            kind: NoiseKind::Gaussian,
            sigma: 0.3,
            ..Default::default()
        };
        let mut p = NoiseProcess::new(&cfg);
        let mut rng = Rng::new(3, 0);
        let xs: Vec<f64> = (0..20_000)
            .flat_map(|_| p.sample(&[0, 5], 3, &mut rng))
            .map(|x| x as f64)
            .collect();
        assert_eq!(xs.len(), 120_000);
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.005 && (var - 0.09).abs() < 0.003,
            "{mean} {var}"
        );
        assert!(p.state().is_empty());
    }

    #[test]
    fn rows_are_independent_and_reset_and_state_round_trip() {
        let cfg = ou(0.2);
        let mut p = NoiseProcess::new(&cfg);
        assert!(p.state().is_empty());
        let fresh = NoiseProcess::from_state(&cfg, 2, Vec::new()).unwrap();
        let mut rng = Rng::new(4, 0);
        let first = p.sample(&[0, 2], 2, &mut rng);
        assert_eq!(
            fresh.clone().sample(&[0, 2], 2, &mut Rng::new(4, 0)),
            first,
            "a restored fresh process is a new one"
        );
        assert_eq!(p.state()[2..4], [0.0, 0.0], "row 1 untouched");
        let saved = NoiseProcess::from_state(&cfg, p.act_dim(), p.state()).unwrap();
        assert_eq!(saved, p);
        let (mut r1, mut r2) = (rng.clone(), rng.clone());
        let mut q = saved.clone();
        assert_eq!(p.sample(&[2, 0], 2, &mut r1), q.sample(&[2, 0], 2, &mut r2));
        p.reset_row(2);
        assert_eq!(p.state()[4..6], [0.0, 0.0]);
        assert_ne!(p.state()[0], 0.0);
        p.reset_row(99);
        p.reset();
        assert!(p.state().iter().all(|&x| x == 0.0));
        assert!(NoiseProcess::from_state(&cfg, 2, vec![0.0; 3]).is_err());
        assert!(NoiseProcess::from_state(&cfg, 1, vec![f32::NAN]).is_err());
        let gauss = NoiseConfig {
            kind: NoiseKind::Gaussian,
            ..cfg
        };
        assert!(NoiseProcess::from_state(&gauss, 1, vec![0.0]).is_err());
    }
}
