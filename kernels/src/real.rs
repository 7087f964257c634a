//! `Real`: the element types we compute in (f32, f64) and the door to every kernel.
//!
//! Each kernel has a plain generic version in [`crate::scalar`] (the default method body);
//! `f32` overrides the hot ones with SIMD, multithreaded versions. `f64` is the reference
//! path for gradient checks and stays plain.

use crate::gemm::{MatMut, MatRef};
use crate::scalar;
use crate::vector;
use std::fmt::{Debug, Display};
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + Debug
    + Display
    + PartialEq
    + PartialOrd
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    fn zero() -> Self;
    fn one() -> Self;
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn from_usize(x: usize) -> Self {
        Self::from_f64(x as f64)
    }
    fn neg_infinity() -> Self;

    // Scalar math.
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
    fn tanh(self) -> Self;
    fn abs(self) -> Self;
    fn powf(self, p: Self) -> Self;
    fn is_finite(self) -> bool;
    fn is_nan(self) -> bool;
    /// The error function, accurate to the type's precision.
    fn erf(self) -> Self {
        Self::from_f64(scalar::erf_f64(self.to_f64()))
    }
    fn max(self, other: Self) -> Self {
        if self >= other || other.is_nan() {
            self
        } else {
            other
        }
    }
    fn min(self, other: Self) -> Self {
        if self <= other || other.is_nan() {
            self
        } else {
            other
        }
    }

    // GEMM.
    /// C = alpha A B + beta C. When beta is zero C is overwritten.
    fn gemm(alpha: Self, a: MatRef<Self>, b: MatRef<Self>, beta: Self, c: MatMut<Self>) {
        crate::gemm::simple::gemm(alpha, a, b, beta, c)
    }
    /// [`Real::gemm`] on at most `threads` threads (1: the calling thread only), for
    /// callers that already run one product per pool thread.
    fn gemm_threads(
        threads: usize,
        alpha: Self,
        a: MatRef<Self>,
        b: MatRef<Self>,
        beta: Self,
        c: MatMut<Self>,
    ) {
        let _ = threads;
        Self::gemm(alpha, a, b, beta, c)
    }
    /// Strided-batched GEMM: C_i = alpha A_i B_i + beta C_i for i < batch, where matrix i of
    /// each operand starts at `data[i * batch_stride]`; a stride of 0 for A or B broadcasts.
    #[allow(clippy::too_many_arguments)]
    fn gemm_batched(
        batch: usize,
        alpha: Self,
        a: MatRef<Self>,
        a_batch_stride: usize,
        b: MatRef<Self>,
        b_batch_stride: usize,
        beta: Self,
        c: MatMut<Self>,
        c_batch_stride: usize,
    ) {
        crate::gemm::gemm_batched(
            batch,
            alpha,
            a,
            a_batch_stride,
            b,
            b_batch_stride,
            beta,
            c,
            c_batch_stride,
        )
    }

    /// [`Real::gemm_batched`] reading B's kept tile packing, if given, wherever a product
    /// takes the tiles with B as its packed operand (`gemm/kept.rs`; f32 only, other
    /// types compute without it). The results equal `gemm_batched`'s bit for bit.
    ///
    /// # Safety
    /// A `kept` was made by [`KeptOperand::new`](crate::gemm::KeptOperand::new) from this
    /// `b`'s slice and view, and b's values have not changed since (a packing of other
    /// data is recognised by its address and not used; one of the same address is trusted).
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm_batched_kept(
        batch: usize,
        alpha: Self,
        a: MatRef<Self>,
        a_batch_stride: usize,
        b: MatRef<Self>,
        b_batch_stride: usize,
        beta: Self,
        c: MatMut<Self>,
        c_batch_stride: usize,
        kept: Option<&crate::gemm::KeptOperand>,
    ) {
        let _ = kept;
        Self::gemm_batched(
            batch,
            alpha,
            a,
            a_batch_stride,
            b,
            b_batch_stride,
            beta,
            c,
            c_batch_stride,
        )
    }

    // Elementwise over contiguous slices (x and y of equal length).
    fn vexp(x: &[Self], y: &mut [Self]) {
        scalar::map(x, y, Self::exp)
    }
    fn vtanh(x: &[Self], y: &mut [Self]) {
        scalar::map(x, y, Self::tanh)
    }
    fn verf(x: &[Self], y: &mut [Self]) {
        scalar::map(x, y, Self::erf)
    }
    /// GELU, tanh approximation: 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3))).
    fn gelu_tanh(x: &[Self], y: &mut [Self]) {
        scalar::gelu_tanh(x, y)
    }
    /// dx += dy * gelu_tanh'(x).
    fn gelu_tanh_backward(x: &[Self], dy: &[Self], dx: &mut [Self]) {
        scalar::gelu_tanh_backward(x, dy, dx)
    }
    /// GELU, exact: 0.5 x (1 + erf(x / sqrt 2)).
    fn gelu_erf(x: &[Self], y: &mut [Self]) {
        scalar::gelu_erf(x, y)
    }
    /// dx += dy * gelu_erf'(x).
    fn gelu_erf_backward(x: &[Self], dy: &[Self], dx: &mut [Self]) {
        scalar::gelu_erf_backward(x, dy, dx)
    }

    // Row kernels: x is R x C row-major, `cols` = C.
    /// y = softmax over each row. A row that is all -inf gives all zeros (no NaN).
    fn softmax_rows(x: &[Self], cols: usize, y: &mut [Self]) {
        scalar::softmax_rows(x, cols, y)
    }
    /// dx += y * (dy - sum(dy * y)) per row, from the softmax output y.
    fn softmax_rows_backward(y: &[Self], dy: &[Self], cols: usize, dx: &mut [Self]) {
        scalar::softmax_rows_backward(y, dy, cols, dx)
    }
    /// y = (x - mean) * rstd per row; writes mean[R] and rstd[R] = 1/sqrt(var + eps)
    /// (biased variance, as layer-norm uses).
    fn layernorm_rows(
        x: &[Self],
        cols: usize,
        eps: Self,
        y: &mut [Self],
        mean: &mut [Self],
        rstd: &mut [Self],
    ) {
        scalar::layernorm_rows(x, cols, eps, y, mean, rstd)
    }
    /// Backward of the normalisation alone, given dxhat (the gradient at (x-mean)*rstd):
    /// dx += rstd * (dxhat - mean(dxhat) - xhat * mean(dxhat * xhat)) per row.
    fn layernorm_rows_backward(
        x: &[Self],
        mean: &[Self],
        rstd: &[Self],
        dxhat: &[Self],
        cols: usize,
        dx: &mut [Self],
    ) {
        scalar::layernorm_rows_backward(x, mean, rstd, dxhat, cols, dx)
    }

    // Reductions over a contiguous slice.
    fn sum(x: &[Self]) -> Self {
        scalar::sum(x)
    }
    fn max_of(x: &[Self]) -> Self {
        scalar::max_of(x)
    }
    fn dot(a: &[Self], b: &[Self]) -> Self {
        scalar::dot(a, b)
    }
}

macro_rules! real_basics {
    () => {
        fn zero() -> Self {
            0.0
        }
        fn one() -> Self {
            1.0
        }
        fn from_f64(x: f64) -> Self {
            x as Self
        }
        fn to_f64(self) -> f64 {
            self as f64
        }
        fn neg_infinity() -> Self {
            Self::NEG_INFINITY
        }
        fn exp(self) -> Self {
            self.exp()
        }
        fn ln(self) -> Self {
            self.ln()
        }
        fn sqrt(self) -> Self {
            self.sqrt()
        }
        fn tanh(self) -> Self {
            self.tanh()
        }
        fn abs(self) -> Self {
            self.abs()
        }
        fn powf(self, p: Self) -> Self {
            self.powf(p)
        }
        fn is_finite(self) -> bool {
            self.is_finite()
        }
        fn is_nan(self) -> bool {
            self.is_nan()
        }
    };
}

impl Real for f64 {
    real_basics!();
}

/// f32 routes its hot kernels to the SIMD / multithreaded implementations.
impl Real for f32 {
    real_basics!();
    fn gemm(alpha: f32, a: MatRef<f32>, b: MatRef<f32>, beta: f32, c: MatMut<f32>) {
        crate::gemm::gemm_f32(alpha, a, b, beta, c)
    }
    fn gemm_threads(
        threads: usize,
        alpha: f32,
        a: MatRef<f32>,
        b: MatRef<f32>,
        beta: f32,
        c: MatMut<f32>,
    ) {
        crate::gemm::gemm_f32_threads(crate::dispatch::isa(), threads, alpha, a, b, beta, c)
    }
    fn gemm_batched(
        batch: usize,
        alpha: f32,
        a: MatRef<f32>,
        a_batch_stride: usize,
        b: MatRef<f32>,
        b_batch_stride: usize,
        beta: f32,
        c: MatMut<f32>,
        c_batch_stride: usize,
    ) {
        crate::gemm::gemm_batched_f32(
            batch,
            alpha,
            a,
            a_batch_stride,
            b,
            b_batch_stride,
            beta,
            c,
            c_batch_stride,
        )
    }
    unsafe fn gemm_batched_kept(
        batch: usize,
        alpha: f32,
        a: MatRef<f32>,
        a_batch_stride: usize,
        b: MatRef<f32>,
        b_batch_stride: usize,
        beta: f32,
        c: MatMut<f32>,
        c_batch_stride: usize,
        kept: Option<&crate::gemm::KeptOperand>,
    ) {
        // SAFETY: a given `kept` is a packing of this `b`, unchanged since (this method's
        // contract), which is all `gemm_batched_f32_on` asks.
        unsafe {
            crate::gemm::batched::gemm_batched_f32_on(
                crate::dispatch::isa(),
                batch,
                alpha,
                a,
                a_batch_stride,
                b,
                b_batch_stride,
                beta,
                c,
                c_batch_stride,
                kept,
            )
        }
    }
    fn vexp(x: &[f32], y: &mut [f32]) {
        vector::exp_f32(x, y)
    }
    fn vtanh(x: &[f32], y: &mut [f32]) {
        vector::tanh_f32(x, y)
    }
    fn verf(x: &[f32], y: &mut [f32]) {
        vector::erf_f32(x, y)
    }
    fn gelu_tanh(x: &[f32], y: &mut [f32]) {
        vector::gelu_tanh_f32(x, y)
    }
    fn gelu_tanh_backward(x: &[f32], dy: &[f32], dx: &mut [f32]) {
        vector::gelu_tanh_backward_f32(x, dy, dx)
    }
    fn gelu_erf(x: &[f32], y: &mut [f32]) {
        vector::gelu_erf_f32(x, y)
    }
    fn gelu_erf_backward(x: &[f32], dy: &[f32], dx: &mut [f32]) {
        vector::gelu_erf_backward_f32(x, dy, dx)
    }
    fn softmax_rows(x: &[f32], cols: usize, y: &mut [f32]) {
        vector::softmax_rows_f32(x, cols, y)
    }
    fn softmax_rows_backward(y: &[f32], dy: &[f32], cols: usize, dx: &mut [f32]) {
        vector::softmax_rows_backward_f32(y, dy, cols, dx)
    }
    fn layernorm_rows(
        x: &[f32],
        cols: usize,
        eps: f32,
        y: &mut [f32],
        mean: &mut [f32],
        rstd: &mut [f32],
    ) {
        vector::layernorm_rows_f32(x, cols, eps, y, mean, rstd)
    }
    fn layernorm_rows_backward(
        x: &[f32],
        mean: &[f32],
        rstd: &[f32],
        dxhat: &[f32],
        cols: usize,
        dx: &mut [f32],
    ) {
        vector::layernorm_rows_backward_f32(x, mean, rstd, dxhat, cols, dx)
    }
    fn sum(x: &[f32]) -> f32 {
        vector::sum_f32(x)
    }
    fn max_of(x: &[f32]) -> f32 {
        vector::max_f32(x)
    }
    fn dot(a: &[f32], b: &[f32]) -> f32 {
        vector::dot_f32(a, b)
    }
}
