//! Vectorised f32 kernels behind `f32`'s [`crate::Real`] methods. Each has the plain generic
//! version in [`crate::scalar`] as its definition.

use crate::scalar;

pub fn exp_f32(x: &[f32], y: &mut [f32]) {
    scalar::map(x, y, f32::exp)
}
pub fn tanh_f32(x: &[f32], y: &mut [f32]) {
    scalar::map(x, y, f32::tanh)
}
pub fn erf_f32(x: &[f32], y: &mut [f32]) {
    scalar::map(x, y, |v| scalar::erf_f64(v as f64) as f32)
}
pub fn gelu_tanh_f32(x: &[f32], y: &mut [f32]) {
    scalar::gelu_tanh(x, y)
}
pub fn gelu_tanh_backward_f32(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    scalar::gelu_tanh_backward(x, dy, dx)
}
pub fn gelu_erf_f32(x: &[f32], y: &mut [f32]) {
    scalar::gelu_erf(x, y)
}
pub fn gelu_erf_backward_f32(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    scalar::gelu_erf_backward(x, dy, dx)
}
pub fn softmax_rows_f32(x: &[f32], cols: usize, y: &mut [f32]) {
    scalar::softmax_rows(x, cols, y)
}
pub fn softmax_rows_backward_f32(y: &[f32], dy: &[f32], cols: usize, dx: &mut [f32]) {
    scalar::softmax_rows_backward(y, dy, cols, dx)
}
pub fn layernorm_rows_f32(
    x: &[f32],
    cols: usize,
    eps: f32,
    y: &mut [f32],
    mean: &mut [f32],
    rstd: &mut [f32],
) {
    scalar::layernorm_rows(x, cols, eps, y, mean, rstd)
}
pub fn layernorm_rows_backward_f32(
    x: &[f32],
    mean: &[f32],
    rstd: &[f32],
    dxhat: &[f32],
    cols: usize,
    dx: &mut [f32],
) {
    scalar::layernorm_rows_backward(x, mean, rstd, dxhat, cols, dx)
}
pub fn sum_f32(x: &[f32]) -> f32 {
    scalar::sum(x)
}
pub fn max_f32(x: &[f32]) -> f32 {
    scalar::max_of(x)
}
pub fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    scalar::dot(a, b)
}
