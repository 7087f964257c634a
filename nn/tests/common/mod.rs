//! Shared helpers: seeded inputs, layer gradient checks, and the "one training step moves
//! every parameter" check.

#![allow(dead_code)]

use humain_autograd::gradcheck::check_leaves;
use humain_autograd::gradcheck::Tolerance;
use humain_autograd::{Result, Var};
use humain_nn::{AdamW, AdamWConfig, Module, ModuleExt, Optimizer};
use humain_tensor::{DType, Rng, Tensor};

pub fn input(shape: &[usize], seed: u64, dtype: DType) -> Tensor {
    Rng::new(seed).uniform_tensor(shape, -1.0, 1.0, dtype)
}

/// Gradient check of `f` with respect to every parameter of `m` (f64) and to `inputs`.
pub fn gradcheck_module<M: Module + ?Sized, F: Fn(&[Var]) -> Result<Var>>(
    m: &M,
    inputs: &[Tensor],
    f: F,
    tol: Tolerance,
) {
    let xs: Vec<Var> = inputs.iter().map(|t| Var::parameter(t.clone())).collect();
    let mut leaves = m.named_parameters();
    for (i, x) in xs.iter().enumerate() {
        leaves.push((format!("input{i}"), x.clone()));
    }
    match check_leaves(|| f(&xs), &leaves, tol, 12) {
        Ok(r) => assert!(r.checked > 0),
        Err(e) => panic!("{e}"),
    }
}

pub fn tol() -> Tolerance {
    Tolerance {
        eps: 1e-6,
        atol: 1e-6,
        rtol: 1e-5,
    }
}

/// Runs `loss` once, steps AdamW, and asserts every parameter of `m` changed.
pub fn one_step_moves_every_parameter<M: Module + ?Sized>(m: &M, loss: impl Fn() -> Result<Var>) {
    let params = m.named_parameters();
    assert!(!params.is_empty());
    let before: Vec<Vec<f64>> = params.iter().map(|(_, v)| v.value().to_vec_f64()).collect();
    let mut opt = AdamW::new(
        params.clone(),
        AdamWConfig {
            lr: 1e-2,
            ..Default::default()
        },
    );
    let grads = loss().unwrap().backward().unwrap();
    opt.step(&grads).unwrap();
    for ((name, v), b) in params.iter().zip(before) {
        assert!(grads.get(v).is_some(), "{name} got no gradient");
        let a = v.value().to_vec_f64();
        assert!(a.iter().zip(&b).any(|(x, y)| x != y), "{name} did not move");
    }
}

/// sum(y * w) for fixed w: a loss that touches every output element differently.
pub fn weighted_sum(y: &Var, seed: u64) -> Result<Var> {
    let w = input(y.shape(), seed, y.dtype());
    y.mul(&Var::constant(w))?.sum_all()
}
