//! Strided-batched GEMM: C_b = alpha A_b B_b + beta C_b for b < batch, where matrix b of
//! each operand starts `b * batch_stride` elements into its slice. A batch stride of 0 for
//! A or B broadcasts one matrix to the whole batch (C's must not be 0 when batch > 1).
//!
//! Small matrices (attention heads) are parallel over the batch, each product on one
//! thread; large ones parallelise inside each product instead.

use super::{check_dims, check_view, driver, injective, Dst, MatMut, MatRef, Src};
use crate::dispatch::{self, Isa};
use crate::Real;

#[allow(clippy::too_many_arguments)]
/// Panics unless `batch` copies of the view, `stride` apart, fit in `len` elements.
fn check_batch(
    len: usize,
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
    batch: usize,
    stride: usize,
    what: &str,
) {
    if batch == 0 || rows == 0 || cols == 0 {
        return;
    }
    let last = (batch - 1)
        .checked_mul(stride)
        .expect("gemm_batched: batch extent overflows usize");
    assert!(
        last <= len,
        "gemm_batched: {what} batch {batch} stride {stride} overruns a buffer of {len}"
    );
    check_view(len - last, rows, cols, rs, cs, what);
}

#[allow(clippy::too_many_arguments)]
fn check_all<T>(
    batch: usize,
    a: &MatRef<T>,
    a_bs: usize,
    b: &MatRef<T>,
    b_bs: usize,
    c: &MatMut<T>,
    c_bs: usize,
) {
    check_dims(a, b, c);
    check_batch(a.data.len(), a.rows, a.cols, a.rs, a.cs, batch, a_bs, "A");
    check_batch(b.data.len(), b.rows, b.cols, b.rs, b.cs, batch, b_bs, "B");
    check_batch(c.data.len(), c.rows, c.cols, c.rs, c.cs, batch, c_bs, "C");
    assert!(
        batch <= 1 || c_bs != 0 || c.rows == 0 || c.cols == 0,
        "gemm_batched: a C batch stride of 0 would make every product write the same matrix"
    );
}

/// The generic batched GEMM: one `T::gemm` per matrix (f64's path).
#[allow(clippy::too_many_arguments)]
pub fn gemm_batched<T: Real>(
    batch: usize,
    alpha: T,
    a: MatRef<T>,
    a_batch_stride: usize,
    b: MatRef<T>,
    b_batch_stride: usize,
    beta: T,
    c: MatMut<T>,
    c_batch_stride: usize,
) {
    check_all(
        batch,
        &a,
        a_batch_stride,
        &b,
        b_batch_stride,
        &c,
        c_batch_stride,
    );
    if c.rows == 0 || c.cols == 0 {
        return;
    }
    for i in 0..batch {
        let ai = MatRef::new(&a.data[i * a_batch_stride..], a.rows, a.cols, a.rs, a.cs);
        let bi = MatRef::new(&b.data[i * b_batch_stride..], b.rows, b.cols, b.rs, b.cs);
        let ci = MatMut::new(
            &mut c.data[i * c_batch_stride..],
            c.rows,
            c.cols,
            c.rs,
            c.cs,
        );
        T::gemm(alpha, ai, bi, beta, ci);
    }
}

/// The f32 batched GEMM behind `f32::gemm_batched`, on the detected ISA path.
#[allow(clippy::too_many_arguments)]
pub fn gemm_batched_f32(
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
    gemm_batched_f32_with(
        dispatch::isa(),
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

/// [`gemm_batched_f32`] on a chosen ISA path (capped at what the CPU has).
#[allow(clippy::too_many_arguments)]
pub fn gemm_batched_f32_with(
    isa: Isa,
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
    // SAFETY: no kept packing to trust.
    unsafe {
        gemm_batched_f32_on(
            isa,
            batch,
            alpha,
            a,
            a_batch_stride,
            b,
            b_batch_stride,
            beta,
            c,
            c_batch_stride,
            None,
        )
    }
}

/// [`gemm_batched_f32_with`], reading B's tile packing from `kept` where a product takes it
/// (`kept.rs`).
///
/// # Safety
/// As [`Real::gemm_batched_kept`](crate::Real::gemm_batched_kept) when `kept` is given.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_batched_f32_on(
    isa: Isa,
    batch: usize,
    alpha: f32,
    a: MatRef<f32>,
    a_batch_stride: usize,
    b: MatRef<f32>,
    b_batch_stride: usize,
    beta: f32,
    c: MatMut<f32>,
    c_batch_stride: usize,
    kept: Option<&super::KeptOperand>,
) {
    check_all(
        batch,
        &a,
        a_batch_stride,
        &b,
        b_batch_stride,
        &c,
        c_batch_stride,
    );
    let (m, n, k) = (c.rows, c.cols, a.cols);
    if batch == 0 || m == 0 || n == 0 {
        return;
    }
    let src = |x: &MatRef<f32>| Src {
        ptr: x.data.as_ptr(),
        rs: x.rs,
        cs: x.cs,
    };
    let (a0, b0) = (src(&a), src(&b));
    let c0 = Dst {
        ptr: c.data.as_mut_ptr(),
        rs: c.rs,
        cs: c.cs,
    };
    let c_injective = injective(&[(c.rs, m), (c.cs, n)]);
    let all_injective = injective(&[(c.rs, m), (c.cs, n), (c_batch_stride, batch)]);
    let avail = super::available_threads();
    // SAFETY: (both paths) every matrix of the batch was checked to lie inside its slice,
    // C is a unique borrow (no overlap with A, B); concurrent writes only to an injective C.
    let one = |i: usize, threads: usize| unsafe {
        let ai = a0.offset(i * a_batch_stride);
        let bi = b0.offset(i * b_batch_stride);
        let ci = c0.offset(i * c_batch_stride);
        super::gemm_raw(isa, threads, m, n, k, alpha, ai, bi, beta, ci, kept)
    };
    let per_matrix = driver::threads_for(m, n, k, avail);
    let total = driver::threads_for(m, n, k.saturating_mul(batch), avail);
    #[cfg(feature = "threads")]
    if all_injective && batch > 1 && per_matrix < avail && total > 1 {
        // Parallel over the batch: each product small enough for one thread.
        use rayon::prelude::*;
        let per_task = batch.div_ceil(total);
        (0..batch)
            .into_par_iter()
            .with_min_len(per_task)
            .for_each(|i| one(i, 1));
        return;
    }
    let _ = (all_injective, total, per_matrix);
    for i in 0..batch {
        one(i, if c_injective { avail } else { 1 });
    }
}
