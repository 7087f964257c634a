//! Row-wise fused ops over the last axis: softmax, log-softmax, layer-norm statistics and
//! its affine.
//! Other axes are moved last, computed, and moved back.

use crate::layout::axis;
use crate::{with_real, Error, Result, Tensor};
use humain_kernels::par::{collect_block_ranges, collect_filled_pieces, MIN_PIECE};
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

    /// y[r, j] = x[r, j] * gamma[j] + beta[j] for x seen as rows [R, C] (C the last axis;
    /// gamma and beta [C], either may be absent), in one pass: LayerNorm's affine without
    /// the intermediate x * gamma tensor. Each element is the product rounded, then the sum
    /// rounded (Rust never fuses them into an FMA), the same arithmetic as `mul(gamma)`
    /// then `add(beta)`; tensor/tests/forward.rs checks the two agree bit for bit.
    pub fn affine_rows(&self, gamma: Option<&Tensor>, beta: Option<&Tensor>) -> Result<Tensor> {
        // A rank-0 x has no C axis; refused, as `mul` would broadcast it to [1] instead.
        let c = *self.shape().last().ok_or_else(|| {
            Error::shape("affine_rows", &[self.shape()], "needs at least one axis")
        })?;
        for p in gamma.iter().chain(beta.iter()) {
            crate::tensor::check_same_dtype("affine_rows", self, p)?;
            if p.shape() != [c] {
                return Err(Error::shape(
                    "affine_rows",
                    &[self.shape(), p.shape()],
                    "gamma and beta must be [C]",
                ));
            }
        }
        let x = self.contiguous();
        with_real!(x.dtype(), "affine_rows", T => {
            let xs = x.contiguous_slice::<T>().expect("contiguous");
            let gv = gamma.map(|g| g.values::<T>("affine_rows")).transpose()?;
            let bv = beta.map(|b| b.values::<T>("affine_rows")).transpose()?;
            let (gs, bs) = (gv.as_deref(), bv.as_deref());
            let rows = xs.len().checked_div(c).unwrap_or(0);
            let pieces = (xs.len() / MIN_PIECE).clamp(1, humain_kernels::gemm::available_threads());
            let y = collect_block_ranges(rows, c, pieces, |first, run| {
                let xr = &xs[first * c..];
                for (o, x) in run.chunks_exact_mut(c).zip(xr.chunks_exact(c)) {
                    match (gs, bs) {
                        (Some(g), Some(b)) => {
                            for (((o, &x), &g), &b) in o.iter_mut().zip(x).zip(g).zip(b) {
                                o.write(x * g + b);
                            }
                        }
                        (Some(g), None) => {
                            for ((o, &x), &g) in o.iter_mut().zip(x).zip(g) {
                                o.write(x * g);
                            }
                        }
                        (None, Some(b)) => {
                            for ((o, &x), &b) in o.iter_mut().zip(x).zip(b) {
                                o.write(x + b);
                            }
                        }
                        (None, None) => {
                            for (o, &x) in o.iter_mut().zip(x) {
                                o.write(x);
                            }
                        }
                    }
                }
            });
            Tensor::from_vec(y, x.shape())
        })
    }

    /// out[j] = sum over r of a[r, j] * b[r, j] for a and b of one shape seen as rows
    /// [R, C] (C the last axis), the rows added in order from r = 0: LayerNorm's gamma
    /// gradient without the [R, C] product tensor. Each product is rounded, then added, the
    /// same arithmetic as `a.mul(b)` then `sum` over the leading axes (whose contiguous path
    /// also adds whole rows in order); tensor/tests/forward.rs checks they agree bit for bit.
    pub fn sum_rows_of_product(&self, other: &Tensor) -> Result<Tensor> {
        crate::tensor::check_same_dtype("sum_rows_of_product", self, other)?;
        if self.shape() != other.shape() || self.rank() == 0 {
            return Err(Error::shape(
                "sum_rows_of_product",
                &[self.shape(), other.shape()],
                "two tensors of one shape, at least one axis",
            ));
        }
        let c = *self.shape().last().expect("rank checked");
        with_real!(self.dtype(), "sum_rows_of_product", T => {
            let (a, b) = (self.values::<T>("sum_rows_of_product")?, other.values::<T>("sum_rows_of_product")?);
            let mut out = vec![T::zero(); c];
            if c > 0 {
                for (ra, rb) in a.chunks_exact(c).zip(b.chunks_exact(c)) {
                    for ((o, &x), &y) in out.iter_mut().zip(ra).zip(rb) {
                        *o += x * y;
                    }
                }
            }
            Tensor::from_vec(out, &[c])
        })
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
            if xs.len() != gs.len() {
                return Err(Error::shape(
                    "gelu backward",
                    &[x.shape(), dy.shape()],
                    "the input and the gradient must have one shape",
                ));
            }
            // Elementwise, so split across the pool; each piece is zeroed by its own thread
            // just before the kernel adds into it.
            let dx = collect_filled_pieces(xs.len(), MIN_PIECE, T::zero(), |start, out| {
                let (x, g) = (&xs[start..start + out.len()], &gs[start..start + out.len()]);
                if tanh_approx {
                    T::gelu_tanh_backward(x, g, out);
                } else {
                    T::gelu_erf_backward(x, g, out);
                }
            });
            Tensor::from_vec(dx, x.shape())
        })
    }
}
