//! Row-wise fused ops over the last axis: softmax, log-softmax, layer-norm statistics.
//! Other axes are moved last, computed, and moved back.

use crate::layout::axis;
use crate::{with_real, Result, Tensor};
use humain_kernels::Real;

/// Runs `f(x_rows, cols) -> y_rows` on the tensor seen as rows along `ax`.
fn along_axis(
    t: &Tensor,
    ax: isize,
    op: &'static str,
    f: impl FnOnce(&Tensor) -> Result<Tensor>,
) -> Result<Tensor> {
    let a = axis(op, ax, t.rank())?;
    let last = t.rank() - 1;
    if a == last {
        return f(&t.contiguous());
    }
    let moved = t.transpose(a as isize, last as isize)?.contiguous();
    f(&moved)?.transpose(a as isize, last as isize)
}

impl Tensor {
    /// softmax along `ax`. A slice that is entirely -inf (every key masked) gives zeros.
    pub fn softmax(&self, ax: isize) -> Result<Tensor> {
        along_axis(self, ax, "softmax", |x| {
            let cols = *x.shape().last().unwrap_or(&1);
            with_real!(x.dtype(), "softmax", T => {
                let xs = x.contiguous_slice::<T>().expect("contiguous");
                let mut y = vec![T::zero(); xs.len()];
                T::softmax_rows(xs, cols, &mut y);
                Tensor::from_vec(y, x.shape())
            })
        })
    }
    /// log-softmax along `ax`: x - logsumexp(x).
    pub fn log_softmax(&self, ax: isize) -> Result<Tensor> {
        self.sub(&self.logsumexp(ax, true)?)
    }

    /// Normalises each row along the last axis: returns (xhat, mean [R], rstd [R]) where
    /// xhat = (x - mean) * rstd and rstd = 1 / sqrt(var + eps), biased variance.
    pub fn layer_norm_rows(&self, eps: f64) -> Result<(Tensor, Tensor, Tensor)> {
        let x = self.contiguous();
        let cols = *x.shape().last().unwrap_or(&1);
        let rows = x.numel() / cols.max(1);
        with_real!(x.dtype(), "layer_norm", T => {
            let xs = x.contiguous_slice::<T>().expect("contiguous");
            let mut y = vec![T::zero(); xs.len()];
            let (mut m, mut r) = (vec![T::zero(); rows], vec![T::zero(); rows]);
            T::layernorm_rows(xs, cols, T::from_f64(eps), &mut y, &mut m, &mut r);
            Ok((Tensor::from_vec(y, x.shape())?, Tensor::from_vec(m, &[rows])?, Tensor::from_vec(r, &[rows])?))
        })
    }
}

/// Backward kernels that autograd calls: contiguous inputs, shapes already checked.
pub mod backward {
    use super::*;

    /// dx = y * (dy - sum(dy * y)) along the last axis.
    pub fn softmax_last(y: &Tensor, dy: &Tensor) -> Result<Tensor> {
        let (y, dy) = (y.contiguous(), dy.contiguous());
        let cols = *y.shape().last().unwrap_or(&1);
        with_real!(y.dtype(), "softmax backward", T => {
            let (ys, gs) = (y.contiguous_slice::<T>().unwrap(), dy.values::<T>("softmax backward")?);
            let mut dx = vec![T::zero(); ys.len()];
            T::softmax_rows_backward(ys, &gs, cols, &mut dx);
            Tensor::from_vec(dx, y.shape())
        })
    }

    /// dx from dxhat for the normalisation part of layer-norm (last axis).
    pub fn layer_norm_rows(
        x: &Tensor,
        mean: &Tensor,
        rstd: &Tensor,
        dxhat: &Tensor,
    ) -> Result<Tensor> {
        let (x, dxhat) = (x.contiguous(), dxhat.contiguous());
        let cols = *x.shape().last().unwrap_or(&1);
        with_real!(x.dtype(), "layer_norm backward", T => {
            let xs = x.contiguous_slice::<T>().unwrap();
            let gs = dxhat.values::<T>("layer_norm backward")?;
            let (m, r) = (mean.values::<T>("layer_norm backward")?, rstd.values::<T>("layer_norm backward")?);
            let mut dx = vec![T::zero(); xs.len()];
            T::layernorm_rows_backward(xs, &m, &r, &gs, cols, &mut dx);
            Tensor::from_vec(dx, x.shape())
        })
    }

    /// dx = dy * gelu'(x), tanh or erf form.
    pub fn gelu(x: &Tensor, dy: &Tensor, tanh_approx: bool) -> Result<Tensor> {
        with_real!(x.dtype(), "gelu backward", T => {
            let xs = x.values::<T>("gelu backward")?;
            let gs = dy.values::<T>("gelu backward")?;
            let mut dx = vec![T::zero(); xs.len()];
            if tanh_approx {
                T::gelu_tanh_backward(&xs, &gs, &mut dx);
            } else {
                T::gelu_erf_backward(&xs, &gs, &mut dx);
            }
            Tensor::from_vec(dx, x.shape())
        })
    }
}
