//! Shared strategies for the gradient-check tests: shapes, seeded values, and the views
//! (transposed, narrowed, broadcast) that put non-contiguous layouts in front of every op.

#![allow(dead_code)]

use humain_autograd::gradcheck::{check, Tolerance};
use humain_autograd::{Result, Var};
use humain_tensor::{DType, Rng, Tensor};
use proptest::prelude::*;

/// Values uniform in [lo, hi), f64, from a seed.
pub fn values(shape: &[usize], seed: u64, lo: f64, hi: f64) -> Tensor {
    Rng::new(seed).uniform_tensor(shape, lo, hi, DType::F64)
}

/// How an input reaches the op: as it is, transposed, narrowed or broadcast.
#[derive(Clone, Copy, Debug)]
pub enum View {
    Plain,
    /// Stored with the last two axes swapped, transposed back (non-unit inner stride).
    Transposed,
    /// Stored with two extra elements on the last axis, narrowed (offset, gaps).
    Narrowed,
    /// Stored with size 1 on the first axis, expanded (stride 0).
    Expanded,
}

pub fn view_strategy() -> impl Strategy<Value = View> {
    prop_oneof![
        Just(View::Plain),
        Just(View::Transposed),
        Just(View::Narrowed),
        Just(View::Expanded)
    ]
}

/// The stored shape that `apply` turns into `target`.
pub fn stored_shape(target: &[usize], v: View) -> Vec<usize> {
    let mut s = target.to_vec();
    let r = s.len();
    match v {
        View::Plain => {}
        View::Transposed if r >= 2 => s.swap(r - 1, r - 2),
        View::Narrowed if r >= 1 => s[r - 1] += 2,
        View::Expanded if r >= 1 => s[0] = 1,
        _ => {}
    }
    s
}

pub fn apply(x: &Var, target: &[usize], v: View) -> Result<Var> {
    let r = target.len();
    match v {
        View::Transposed if r >= 2 => x.transpose(-1, -2),
        View::Narrowed if r >= 1 => x.narrow(-1, 1, target[r - 1]),
        View::Expanded if r >= 1 => x.expand(target),
        _ => Ok(x.clone()),
    }
}

pub fn shape_strategy(
    min_rank: usize,
    max_rank: usize,
    max_dim: usize,
) -> impl Strategy<Value = Vec<usize>> {
    prop::collection::vec(1..=max_dim, min_rank..=max_rank)
}

/// Runs the checker and turns its error into a test failure with the message.
pub fn assert_grads<F: Fn(&[Var]) -> Result<Var>>(f: F, inputs: &[Tensor]) {
    assert_grads_tol(f, inputs, Tolerance::default())
}

pub fn assert_grads_tol<F: Fn(&[Var]) -> Result<Var>>(f: F, inputs: &[Tensor], tol: Tolerance) {
    if let Err(e) = check(f, inputs, tol) {
        panic!("{e}");
    }
}

pub fn cases(n: u32) -> ProptestConfig {
    ProptestConfig {
        cases: n,
        ..ProptestConfig::default()
    }
}
