//! AVX2 + FMA lanes (8 x f32) and the `#[target_feature]` entry points that instantiate the
//! generic kernels with them.

use super::simd::Simd;
use std::arch::x86_64::*;

#[derive(Clone, Copy)]
pub(crate) struct Avx2;

impl Simd for Avx2 {
    type V = __m256;
    /// All-ones / all-zeros lanes, as the compares produce them.
    type M = __m256;
    const LANES: usize = 8;

    #[inline(always)]
    unsafe fn splat(x: f32) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m256 {
        // SAFETY: the caller has AVX2 and FMA enabled and `p` valid for 8 f32 reads (the trait's
        // contract).
        unsafe { _mm256_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m256) {
        // SAFETY: the caller has AVX2 and FMA enabled and `p` valid for 8 f32 writes (the trait's
        // contract).
        unsafe { _mm256_storeu_ps(p, v) }
    }
    #[inline(always)]
    unsafe fn add(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn fma(a: __m256, b: __m256, c: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn fnma(a: __m256, b: __m256, c: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_fnmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn min(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_min_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_max_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn abs(a: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), a) }
    }
    #[inline(always)]
    unsafe fn sign_bit(a: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_and_ps(_mm256_set1_ps(-0.0), a) }
    }
    #[inline(always)]
    unsafe fn or_bits(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_or_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn round(a: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(a) }
    }
    #[inline(always)]
    unsafe fn pow2i(k: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe {
            let e = _mm256_add_epi32(_mm256_cvtps_epi32(k), _mm256_set1_epi32(127));
            _mm256_castsi256_ps(_mm256_slli_epi32::<23>(e))
        }
    }
    #[inline(always)]
    unsafe fn lt(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn gt(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn is_nan(a: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_cmp_ps::<_CMP_UNORD_Q>(a, a) }
    }
    #[inline(always)]
    unsafe fn mask_or(a: __m256, b: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_or_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn any(m: __m256) -> bool {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_movemask_ps(m) != 0 }
    }
    #[inline(always)]
    unsafe fn select(m: __m256, t: __m256, f: __m256) -> __m256 {
        // SAFETY: register-only lane ops; the caller has AVX2 and FMA enabled (trait contract).
        unsafe { _mm256_blendv_ps(f, t, m) }
    }
}

entry_points!("avx2,fma", Avx2);
