//! Smoke tests proving that `tch` links against the bootstrapped libtorch and
//! actually runs (forward pass and one optimiser step) on the CPU.
//!
//! If these fail to link or fail at start-up with "cannot open shared object
//! file", run `scripts/bootstrap` (or `make bootstrap`) first: it points
//! `LIBTORCH` at the venv's torch and bakes an rpath into test binaries.

use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// A 3 -> 8 -> 1 MLP with a ReLU in between, built in `vs`.
fn tiny_mlp(vs: &nn::VarStore) -> nn::Sequential {
    let root = vs.root();
    nn::seq()
        .add(nn::linear(&root / "hidden", 3, 8, Default::default()))
        .add_fn(|xs| xs.relu())
        .add(nn::linear(&root / "out", 8, 1, Default::default()))
}

fn scalar(t: &Tensor) -> f64 {
    t.double_value(&[])
}

#[test]
fn a_tiny_mlp_runs_a_forward_pass_on_cpu() {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = tiny_mlp(&vs);

    let xs = Tensor::from_slice(&[0.1f32, -0.2, 0.3, 1.0, 2.0, -3.0]).reshape([2, 3]);
    let ys = tch::no_grad(|| net.forward(&xs));

    assert_eq!(ys.size(), vec![2, 1]);
    assert_eq!(ys.kind(), Kind::Float);
    assert_eq!(ys.device(), Device::Cpu);
    let values = Vec::<f32>::try_from(ys.flatten(0, -1)).expect("output converts to Vec<f32>");
    assert_eq!(values.len(), 2);
    assert!(
        values.iter().all(|v| v.is_finite()),
        "forward pass produced non-finite values: {values:?}"
    );
    // Two hidden + two output parameter tensors were registered.
    assert_eq!(vs.trainable_variables().len(), 4);
}

#[test]
fn one_adam_step_decreases_the_loss_of_a_tiny_regression() {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = tiny_mlp(&vs);
    let mut opt = nn::Adam::default()
        .build(&vs, 1e-2)
        .expect("Adam optimiser builds");

    // Target: y = x0 - 2 x1 + 0.5 x2 on a fixed batch of 16 points.
    let xs = Tensor::randn([16, 3], (Kind::Float, Device::Cpu));
    let weights = Tensor::from_slice(&[1.0f32, -2.0, 0.5]).reshape([3, 1]);
    let ys = xs.matmul(&weights);

    let loss_of = |net: &nn::Sequential| net.forward(&xs).mse_loss(&ys, tch::Reduction::Mean);

    let loss = loss_of(&net);
    let before = scalar(&loss);
    opt.backward_step(&loss);
    let after = tch::no_grad(|| scalar(&loss_of(&net)));

    assert!(
        before.is_finite() && after.is_finite(),
        "loss {before} -> {after}"
    );
    assert!(
        before > 0.0,
        "the untrained net should not fit exactly (loss {before})"
    );
    assert!(
        after < before,
        "one Adam step should decrease the loss, got {before} -> {after}"
    );
}
