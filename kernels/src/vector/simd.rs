//! `Simd`: the handful of lane operations the f32 kernels are written in, so each kernel is
//! written once (in `math.rs` and `kernels.rs`) and instantiated per instruction set.
//!
//! Every method is `#[inline(always)]` and `unsafe`: it is only sound to call from code
//! compiled with the instruction set enabled, which is what the `#[target_feature]` entry
//! points in `avx512.rs` / `avx2.rs` are. Inlining everything into those entry points is
//! what lets LLVM emit the intrinsics in place (a non-inlined call would lose the feature).

/// Widest vector we support, in f32 lanes (tail buffers are this long).
pub(crate) const MAX_LANES: usize = 16;

/// The lane vocabulary of one instruction set.
///
/// # Safety
/// Every method is `unsafe` for one reason shared by all: it may only run in code compiled
/// with the implementation's instruction set enabled (AVX2 and FMA for `Avx2`, AVX-512F for
/// `Avx512`), on a CPU that has it; in practice, inlined into the `#[target_feature]` entry
/// points of `avx2.rs` / `avx512.rs`, which `dispatch!` calls only after the CPU check. The
/// methods that touch memory say what else they need.
pub(crate) trait Simd: Copy {
    /// A vector of `LANES` f32.
    type V: Copy;
    /// A per-lane boolean.
    type M: Copy;
    const LANES: usize;

    unsafe fn splat(x: f32) -> Self::V;
    /// Unaligned load of `LANES` values starting at `p`.
    ///
    /// # Safety
    /// As for every method (see [`Simd`]), and `p` valid for `LANES` f32 reads.
    unsafe fn load(p: *const f32) -> Self::V;
    /// Unaligned store of `LANES` values starting at `p`.
    ///
    /// # Safety
    /// As for every method (see [`Simd`]), and `p` valid for `LANES` f32 writes.
    unsafe fn store(p: *mut f32, v: Self::V);

    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn div(a: Self::V, b: Self::V) -> Self::V;
    /// a * b + c, one rounding.
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// c - a * b, one rounding.
    unsafe fn fnma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// x86 semantics: if either operand is NaN the result is `b`. So `min(limit, x)` passes
    /// a NaN `x` through, which is how the clamps below keep NaN propagating.
    unsafe fn min(a: Self::V, b: Self::V) -> Self::V;
    /// Same NaN rule as [`Simd::min`].
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn abs(a: Self::V) -> Self::V;
    /// Only the sign bit of each lane (`a & 0x8000_0000`).
    unsafe fn sign_bit(a: Self::V) -> Self::V;
    /// Bitwise or (used to put a sign bit back onto a magnitude).
    unsafe fn or_bits(a: Self::V, b: Self::V) -> Self::V;
    /// Round to nearest integer, ties to even.
    unsafe fn round(a: Self::V) -> Self::V;
    /// 2^k for lanes holding integers k in [-126, 127] (built from the exponent bits).
    unsafe fn pow2i(k: Self::V) -> Self::V;

    /// a < b (false if either is NaN).
    unsafe fn lt(a: Self::V, b: Self::V) -> Self::M;
    /// a > b (false if either is NaN).
    unsafe fn gt(a: Self::V, b: Self::V) -> Self::M;
    unsafe fn is_nan(a: Self::V) -> Self::M;
    unsafe fn mask_or(a: Self::M, b: Self::M) -> Self::M;
    unsafe fn any(m: Self::M) -> bool;
    /// `t` where `m` is set, else `f`.
    unsafe fn select(m: Self::M, t: Self::V, f: Self::V) -> Self::V;

    /// Load `x.len() < LANES` values, the missing lanes set to `fill`. Never reads past `x`.
    ///
    /// # Safety
    /// As for every method (see [`Simd`]), and `x.len() <= LANES`.
    #[inline(always)]
    unsafe fn load_tail(x: &[f32], fill: f32) -> Self::V {
        debug_assert!(x.len() <= Self::LANES);
        let mut buf = [fill; MAX_LANES];
        buf[..x.len()].copy_from_slice(x);
        // SAFETY: `buf` holds MAX_LANES >= LANES floats; the instruction set is enabled (this
        // method's contract).
        unsafe { Self::load(buf.as_ptr()) }
    }

    /// Store the first `y.len() < LANES` lanes of `v`. Never writes past `y`.
    ///
    /// # Safety
    /// As for every method (see [`Simd`]), and `y.len() <= LANES`.
    #[inline(always)]
    unsafe fn store_tail(y: &mut [f32], v: Self::V) {
        debug_assert!(y.len() <= Self::LANES);
        let mut buf = [0.0f32; MAX_LANES];
        // SAFETY: `buf` holds MAX_LANES >= LANES floats; the instruction set is enabled (this
        // method's contract).
        unsafe { Self::store(buf.as_mut_ptr(), v) };
        let n = y.len();
        y.copy_from_slice(&buf[..n]);
    }

    /// Sum of the lanes, as a pairwise tree.
    #[inline(always)]
    unsafe fn reduce_add(v: Self::V) -> f32 {
        let mut buf = [0.0f32; MAX_LANES];
        // SAFETY: `buf` holds MAX_LANES >= LANES floats; the instruction set is enabled (this
        // method's contract).
        unsafe { Self::store(buf.as_mut_ptr(), v) };
        let mut n = Self::LANES;
        while n > 1 {
            n /= 2;
            for i in 0..n {
                buf[i] += buf[i + n];
            }
        }
        buf[0]
    }

    /// Largest lane (callers have already ruled out NaN).
    #[inline(always)]
    unsafe fn reduce_max(v: Self::V) -> f32 {
        let mut buf = [0.0f32; MAX_LANES];
        // SAFETY: `buf` holds MAX_LANES >= LANES floats; the instruction set is enabled (this
        // method's contract).
        unsafe { Self::store(buf.as_mut_ptr(), v) };
        buf[..Self::LANES]
            .iter()
            .fold(f32::NEG_INFINITY, |m, &x| if x > m { x } else { m })
    }
}
