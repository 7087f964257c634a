//! The slice kernels, written once over [`Simd`] lanes: loops, tails and reductions around
//! the per-lane math of `math.rs`. Semantics are those of the definitions in
//! [`crate::scalar`] (backward kernels accumulate into `dx`; an all -inf softmax row is 0).
//!
//! Full vectors are loaded straight from the slices; the last `len % LANES` elements go
//! through `load_tail` / `store_tail` (a stack buffer by default, masked loads and stores
//! on AVX-512), so nothing reads or writes past a slice end. Lengths are asserted before
//! any pointer arithmetic.

use super::math;
use super::simd::{Simd, MAX_LANES};
use crate::scalar;

/// y[i] = f(x[i]).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn map<S: Simd>(x: &[f32], y: &mut [f32], f: impl Fn(S::V) -> S::V) {
    assert_eq!(x.len(), y.len());
    let (n, l) = (x.len(), S::LANES);
    let (xp, yp) = (x.as_ptr(), y.as_mut_ptr());
    let mut i = 0;
    while i + l <= n {
        // SAFETY: `i + l <= n` and x, y both have n elements (asserted above), so the l lanes
        // at i are inside both; `S`'s instruction set is enabled (this function's contract).
        unsafe { S::store(yp.add(i), f(S::load(xp.add(i)))) };
        i += l;
    }
    if i < n {
        // SAFETY: the tails are slices shorter than l; `S`'s instruction set is enabled (this
        // function's contract).
        unsafe { S::store_tail(&mut y[i..], f(S::load_tail(&x[i..], 0.0))) };
    }
}

/// dx[i] += dy[i] * f(x[i]).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn map_grad<S: Simd>(x: &[f32], dy: &[f32], dx: &mut [f32], f: impl Fn(S::V) -> S::V) {
    assert!(x.len() == dy.len() && x.len() == dx.len());
    let (n, l) = (x.len(), S::LANES);
    let (xp, gp, dp) = (x.as_ptr(), dy.as_ptr(), dx.as_mut_ptr());
    let mut i = 0;
    while i + l <= n {
        // SAFETY: `i + l <= n` and x, dy, dx all have n elements (asserted above), so the l
        // lanes at i are inside each; `S`'s instruction set is enabled (this function's contract).
        unsafe {
            let d = S::fma(
                S::load(gp.add(i)),
                f(S::load(xp.add(i))),
                S::load(dp.add(i)),
            );
            S::store(dp.add(i), d);
        }
        i += l;
    }
    if i < n {
        // SAFETY: the tails are slices shorter than l; `S`'s instruction set is enabled (this
        // function's contract).
        let d = unsafe {
            S::fma(
                S::load_tail(&dy[i..], 0.0),
                f(S::load_tail(&x[i..], 0.0)),
                S::load_tail(&dx[i..], 0.0),
            )
        };
        // SAFETY: as above.
        unsafe { S::store_tail(&mut dx[i..], d) };
    }
}

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn exp<S: Simd>(x: &[f32], y: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map` and the lane
    // math need.
    unsafe {
        map::<S>(
            x,
            y,
            #[inline(always)]
            |v| math::exp::<S>(v),
        )
    }
}
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn tanh<S: Simd>(x: &[f32], y: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map` and the lane
    // math need.
    unsafe {
        map::<S>(
            x,
            y,
            #[inline(always)]
            |v| math::tanh::<S>(v),
        )
    }
}
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn erf<S: Simd>(x: &[f32], y: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map` and the lane
    // math need.
    unsafe {
        map::<S>(
            x,
            y,
            #[inline(always)]
            |v| math::erf::<S>(v),
        )
    }
}
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_tanh<S: Simd>(x: &[f32], y: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map` and the lane
    // math need.
    unsafe {
        map::<S>(
            x,
            y,
            #[inline(always)]
            |v| math::gelu_tanh::<S>(v),
        )
    }
}
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_tanh_backward<S: Simd>(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map_grad` and the
    // lane math need.
    unsafe {
        map_grad::<S>(
            x,
            dy,
            dx,
            #[inline(always)]
            |v| math::gelu_tanh_grad::<S>(v),
        )
    }
}
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_erf<S: Simd>(x: &[f32], y: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map` and the lane
    // math need.
    unsafe {
        map::<S>(
            x,
            y,
            #[inline(always)]
            |v| math::gelu_erf::<S>(v),
        )
    }
}
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_erf_backward<S: Simd>(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map_grad` and the
    // lane math need.
    unsafe {
        map_grad::<S>(
            x,
            dy,
            dx,
            #[inline(always)]
            |v| math::gelu_erf_grad::<S>(v),
        )
    }
}

// ---------------------------------------------------------------------------------------
// Reductions
//
// Accurate sums: within a block of BLOCK elements, 4 vector accumulators (so each lane adds
// at most BLOCK / (4 LANES) terms in f32) and a pairwise tree across lanes; block sums are
// added in f64. The error is then a block's (about 2^-24 * 10 relative to sum |x|), not
// growing with n. Four independent accumulators also hide the add latency.

const BLOCK: usize = 512;

/// v with lanes k..LANES set to 0.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn keep_first<S: Simd>(v: S::V, k: usize) -> S::V {
    let mut buf = [0.0f32; MAX_LANES];
    // SAFETY: `buf` holds MAX_LANES >= LANES floats, and `&buf[..k]` is bounds-checked;
    // `S`'s instruction set is enabled (this function's contract).
    unsafe {
        S::store(buf.as_mut_ptr(), v);
        S::load_tail(&buf[..k], 0.0)
    }
}

/// Sum over one block (any length; ends in a tail), with per-element term f(a_i, b_i).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
/// `a.len() == b.len()`.
#[inline(always)]
unsafe fn block_sum2<S: Simd>(a: &[f32], b: &[f32], f: impl Fn(S::V, S::V, S::V) -> S::V) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let (n, l) = (a.len(), S::LANES);
    let (ap, bp) = (a.as_ptr(), b.as_ptr());
    // SAFETY: `S`'s instruction set is enabled (this function's contract).
    let z = unsafe { S::splat(0.0) };
    let (mut s0, mut s1, mut s2, mut s3) = (z, z, z, z);
    let mut i = 0;
    while i + 4 * l <= n {
        // SAFETY: `i + 4 l <= n` and a, b both have n elements (this function's contract), so the
        // four vectors at i, i + l, i + 2l, i + 3l are inside both; `S`'s instruction set is
        // enabled (this function's contract).
        unsafe {
            s0 = f(S::load(ap.add(i)), S::load(bp.add(i)), s0);
            s1 = f(S::load(ap.add(i + l)), S::load(bp.add(i + l)), s1);
            s2 = f(S::load(ap.add(i + 2 * l)), S::load(bp.add(i + 2 * l)), s2);
            s3 = f(S::load(ap.add(i + 3 * l)), S::load(bp.add(i + 3 * l)), s3);
        }
        i += 4 * l;
    }
    while i + l <= n {
        // SAFETY: `i + l <= n` = a.len() = b.len(); `S`'s instruction set is enabled (this
        // function's contract).
        unsafe { s0 = f(S::load(ap.add(i)), S::load(bp.add(i)), s0) };
        i += l;
    }
    if i < n {
        // The term of a zero-filled lane need not be 0 (e.g. (0 - mean)^2), so only the
        // first n - i lanes of it are kept.
        // SAFETY: the tails are slices shorter than l, and n - i < l; `S`'s instruction set is
        // enabled (this function's contract).
        unsafe {
            let t = f(S::load_tail(&a[i..], 0.0), S::load_tail(&b[i..], 0.0), z);
            s1 = S::add(s1, keep_first::<S>(t, n - i));
        }
    }
    // SAFETY: `S`'s instruction set is enabled (this function's contract).
    unsafe { S::reduce_add(S::add(S::add(s0, s1), S::add(s2, s3))) }
}

/// sum_i f(a_i, b_i, acc) over all of a, b: f32 blocks, f64 across blocks.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn sum2<S: Simd>(a: &[f32], b: &[f32], f: impl Fn(S::V, S::V, S::V) -> S::V + Copy) -> f32 {
    assert_eq!(a.len(), b.len());
    if a.len() <= BLOCK {
        // SAFETY: a and b have equal lengths (asserted above); `S`'s instruction set is enabled
        // (this function's contract).
        return unsafe { block_sum2::<S>(a, b, f) };
    }
    let mut total = 0.0f64;
    for (ca, cb) in a.chunks(BLOCK).zip(b.chunks(BLOCK)) {
        // SAFETY: equal lengths cut into the same chunks give chunks of equal lengths;
        // `S`'s instruction set is enabled (this function's contract).
        total += unsafe { block_sum2::<S>(ca, cb, f) } as f64;
    }
    total as f32
}

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn sum<S: Simd>(x: &[f32]) -> f32 {
    // The second operand is ignored; passing x again keeps one code path.
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `sum2` and the
    // closure's lane op need.
    unsafe {
        sum2::<S>(
            x,
            x,
            #[inline(always)]
            |a, _, s| S::add(s, a),
        )
    }
}

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn dot<S: Simd>(a: &[f32], b: &[f32]) -> f32 {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `sum2` and the
    // closure's lane op need.
    unsafe {
        sum2::<S>(
            a,
            b,
            #[inline(always)]
            |x, y, s| S::fma(x, y, s),
        )
    }
}

/// Largest element, NaN if any is NaN (then exactly the scalar definition's NaN, the first
/// one, found by rescanning: NaN is the rare case), -inf if empty.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn max<S: Simd>(x: &[f32]) -> f32 {
    let (n, l) = (x.len(), S::LANES);
    let xp = x.as_ptr();
    // SAFETY: `S`'s instruction set is enabled (this function's contract).
    let ninf = unsafe { S::splat(f32::NEG_INFINITY) };
    let (mut m0, mut m1) = (ninf, ninf);
    // SAFETY: `S`'s instruction set is enabled (this function's contract).
    let mut nan = unsafe { S::is_nan(ninf) };
    let mut i = 0;
    while i + 2 * l <= n {
        // SAFETY: `i + 2 l <= n` = x.len(), so both vectors, at i and i + l, are inside x;
        // `S`'s instruction set is enabled (this function's contract).
        unsafe {
            let (a, b) = (S::load(xp.add(i)), S::load(xp.add(i + l)));
            nan = S::mask_or(nan, S::mask_or(S::is_nan(a), S::is_nan(b)));
            m0 = S::max(m0, a);
            m1 = S::max(m1, b);
        }
        i += 2 * l;
    }
    while i + l <= n {
        // SAFETY: `i + l <= n` = x.len(); `S`'s instruction set is enabled (this function's
        // contract).
        unsafe {
            let a = S::load(xp.add(i));
            nan = S::mask_or(nan, S::is_nan(a));
            m0 = S::max(m0, a);
        }
        i += l;
    }
    if i < n {
        // SAFETY: the tail is a slice shorter than l; `S`'s instruction set is enabled (this
        // function's contract).
        unsafe {
            let a = S::load_tail(&x[i..], f32::NEG_INFINITY);
            nan = S::mask_or(nan, S::is_nan(a));
            m1 = S::max(m1, a);
        }
    }
    // SAFETY: `S`'s instruction set is enabled (this function's contract).
    if unsafe { S::any(nan) } {
        return scalar::max_of(x);
    }
    // SAFETY: `S`'s instruction set is enabled (this function's contract).
    unsafe { S::reduce_max(S::max(m0, m1)) }
}

// ---------------------------------------------------------------------------------------
// Row softmax

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn softmax_rows<S: Simd>(x: &[f32], cols: usize, y: &mut [f32]) {
    assert_eq!(x.len(), y.len());
    if cols == 0 {
        return;
    }
    for (xr, yr) in x.chunks_exact(cols).zip(y.chunks_exact_mut(cols)) {
        // SAFETY: `S`'s instruction set is enabled (this function's contract).
        let m = unsafe { max::<S>(xr) };
        if m == f32::NEG_INFINITY {
            // Every entry masked: define the row as all zeros rather than NaN.
            yr.fill(0.0);
            continue;
        }
        // y = e^{x - m} (the largest term is 1, so the sum cannot overflow), then scale.
        // SAFETY: `S`'s instruction set is enabled (this function's contract), all these slice
        // kernels and the closure's lane math need.
        unsafe {
            let mv = S::splat(m);
            map::<S>(
                xr,
                yr,
                #[inline(always)]
                |v| math::exp::<S>(S::sub(v, mv)),
            );
            let inv = S::splat(1.0 / sum::<S>(yr));
            scale_in_place::<S>(yr, inv);
        }
    }
}

/// y[i] *= k.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn scale_in_place<S: Simd>(y: &mut [f32], k: S::V) {
    let (n, l, yp) = (y.len(), S::LANES, y.as_mut_ptr());
    let mut i = 0;
    while i + l <= n {
        // SAFETY: `i + l <= n` = y.len(), so the l lanes at i are inside y; `S`'s instruction set
        // is enabled (this function's contract).
        unsafe { S::store(yp.add(i), S::mul(S::load(yp.add(i)), k)) };
        i += l;
    }
    if i < n {
        // SAFETY: the tail is a slice shorter than l; `S`'s instruction set is enabled (this
        // function's contract).
        unsafe {
            let v = S::mul(S::load_tail(&y[i..], 0.0), k);
            S::store_tail(&mut y[i..], v);
        }
    }
}

/// dx += y * (dy - <y, dy>) per row.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn softmax_rows_backward<S: Simd>(
    y: &[f32],
    dy: &[f32],
    cols: usize,
    dx: &mut [f32],
) {
    assert!(y.len() == dy.len() && y.len() == dx.len());
    if cols == 0 {
        return;
    }
    for ((yr, gr), dr) in y
        .chunks_exact(cols)
        .zip(dy.chunks_exact(cols))
        .zip(dx.chunks_exact_mut(cols))
    {
        // Reuse map_grad's loop: dx += y * (dy - s), with "x" = dy and "dy" = y.
        // SAFETY: `S`'s instruction set is enabled (this function's contract), all these slice
        // kernels and the closure's lane op need.
        unsafe {
            let s = S::splat(dot::<S>(yr, gr));
            map_grad::<S>(
                gr,
                yr,
                dr,
                #[inline(always)]
                |g| S::sub(g, s),
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// Row layer norm (biased variance; writes mean and rstd for the backward pass)

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn layernorm_rows<S: Simd>(
    x: &[f32],
    cols: usize,
    eps: f32,
    y: &mut [f32],
    mean: &mut [f32],
    rstd: &mut [f32],
) {
    assert_eq!(x.len(), y.len());
    if cols == 0 {
        return;
    }
    let n = cols as f32;
    for (r, (xr, yr)) in x
        .chunks_exact(cols)
        .zip(y.chunks_exact_mut(cols))
        .enumerate()
    {
        // SAFETY: `S`'s instruction set is enabled (this function's contract), all these slice
        // kernels and the closures' lane ops need.
        let (m, rs) = unsafe {
            let m = sum::<S>(xr) / n;
            let mv = S::splat(m);
            // Two passes (mean, then squared deviations): no cancellation for rows with a
            // large mean, and a constant row gives a variance of only the mean's rounding
            // squared.
            let var = sum2::<S>(
                xr,
                xr,
                #[inline(always)]
                |a, _, s| {
                    let d = S::sub(a, mv);
                    S::fma(d, d, s)
                },
            ) / n;
            let rs = 1.0 / (var + eps).sqrt();
            let rv = S::splat(rs);
            map::<S>(
                xr,
                yr,
                #[inline(always)]
                |a| S::mul(S::sub(a, mv), rv),
            );
            (m, rs)
        };
        mean[r] = m;
        rstd[r] = rs;
    }
}

/// rstd * (g - g_mean - xhat * gx_mean), xhat = (a - mean) * rstd.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn ln_grad_term<S: Simd>(a: S::V, g: S::V, m: S::V, rs: S::V, gm: S::V, gxm: S::V) -> S::V {
    // SAFETY: lane arithmetic only; `S`'s instruction set is enabled (this function's contract).
    unsafe {
        let xh = S::mul(S::sub(a, m), rs);
        S::mul(rs, S::fnma(xh, gxm, S::sub(g, gm)))
    }
}

/// dx += rstd * (g - mean(g) - xhat * mean(g * xhat)) per row, xhat = (x - mean) * rstd.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn layernorm_rows_backward<S: Simd>(
    x: &[f32],
    mean: &[f32],
    rstd: &[f32],
    dxhat: &[f32],
    cols: usize,
    dx: &mut [f32],
) {
    if cols == 0 {
        return;
    }
    let n = cols as f32;
    for (r, ((xr, gr), dr)) in x
        .chunks_exact(cols)
        .zip(dxhat.chunks_exact(cols))
        .zip(dx.chunks_exact_mut(cols))
        .enumerate()
    {
        // SAFETY: `S`'s instruction set is enabled (this function's contract), all these slice
        // kernels and the closure's lane ops need; `mean[r]`
        // and `rstd[r]` are bounds-checked.
        let (mv, rv, gm, gxm) = unsafe {
            let (mv, rv) = (S::splat(mean[r]), S::splat(rstd[r]));
            // term 1: mean of dxhat; term 2: mean of dxhat * xhat
            let g_mean = sum::<S>(gr) / n;
            let gx_mean = sum2::<S>(
                xr,
                gr,
                #[inline(always)]
                |a, g, s| S::fma(g, S::mul(S::sub(a, mv), rv), s),
            ) / n;
            (mv, rv, S::splat(g_mean), S::splat(gx_mean))
        };
        // dx += rstd * (g - g_mean - xhat * gx_mean)
        let (l, xp, gp, dp) = (S::LANES, xr.as_ptr(), gr.as_ptr(), dr.as_mut_ptr());
        let mut i = 0;
        while i + l <= cols {
            // SAFETY: xr, gr and dr are rows of exactly `cols` elements (chunks_exact) and `i + l
            // <= cols`, so the l lanes at i are inside each; `S`'s instruction set is enabled (this
            // function's contract).
            unsafe {
                let d = S::add(
                    S::load(dp.add(i)),
                    ln_grad_term::<S>(S::load(xp.add(i)), S::load(gp.add(i)), mv, rv, gm, gxm),
                );
                S::store(dp.add(i), d);
            }
            i += l;
        }
        if i < cols {
            // SAFETY: the tails are slices shorter than l; `S`'s instruction set is enabled (this
            // function's contract).
            unsafe {
                let d = S::add(
                    S::load_tail(&dr[i..], 0.0),
                    ln_grad_term::<S>(
                        S::load_tail(&xr[i..], 0.0),
                        S::load_tail(&gr[i..], 0.0),
                        mv,
                        rv,
                        gm,
                        gxm,
                    ),
                );
                S::store_tail(&mut dr[i..], d);
            }
        }
    }
}

/// The normal cdf on a slice, for testing `math::normal_cdf` directly.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[cfg(test)]
#[inline(always)]
pub(crate) unsafe fn normal_cdf<S: Simd>(x: &[f32], y: &mut [f32]) {
    // SAFETY: `S`'s instruction set is enabled (this function's contract), all `map` and the lane
    // math need.
    unsafe {
        map::<S>(
            x,
            y,
            #[inline(always)]
            |v| math::normal_cdf::<S>(v),
        )
    }
}
