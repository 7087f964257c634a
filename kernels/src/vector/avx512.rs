//! AVX-512F lanes (16 x f32) and the `#[target_feature]` entry points that instantiate the
//! generic kernels with them.

use super::simd::Simd;
use std::arch::x86_64::*;

#[derive(Clone, Copy)]
pub(crate) struct Avx512;

impl Simd for Avx512 {
    type V = __m512;
    type M = __mmask16;
    const LANES: usize = 16;

    #[inline(always)]
    unsafe fn splat(x: f32) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m512 {
        // SAFETY: the caller has AVX-512F enabled and `p` valid for 16 f32 reads (the trait's
        // contract).
        unsafe { _mm512_loadu_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m512) {
        // SAFETY: the caller has AVX-512F enabled and `p` valid for 16 f32 writes (the trait's
        // contract).
        unsafe { _mm512_storeu_ps(p, v) }
    }
    #[inline(always)]
    unsafe fn add(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_sub_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_mul_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_div_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn fma(a: __m512, b: __m512, c: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn fnma(a: __m512, b: __m512, c: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_fnmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn min(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_min_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_max_ps(a, b) }
    }
    // AVX-512F has no float and/or (that is AVX-512DQ), so the bit ops go through integers.
    #[inline(always)]
    unsafe fn abs(a: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe {
            let m = _mm512_set1_epi32(0x7fff_ffff);
            _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(a), m))
        }
    }
    #[inline(always)]
    unsafe fn sign_bit(a: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe {
            let m = _mm512_set1_epi32(i32::MIN);
            _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(a), m))
        }
    }
    #[inline(always)]
    unsafe fn or_bits(a: __m512, b: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe {
            _mm512_castsi512_ps(_mm512_or_si512(
                _mm512_castps_si512(a),
                _mm512_castps_si512(b),
            ))
        }
    }
    #[inline(always)]
    unsafe fn round(a: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(a) }
    }
    #[inline(always)]
    unsafe fn pow2i(k: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe {
            let e = _mm512_add_epi32(_mm512_cvtps_epi32(k), _mm512_set1_epi32(127));
            _mm512_castsi512_ps(_mm512_slli_epi32::<23>(e))
        }
    }
    #[inline(always)]
    unsafe fn lt(a: __m512, b: __m512) -> __mmask16 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn gt(a: __m512, b: __m512) -> __mmask16 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a, b) }
    }
    #[inline(always)]
    unsafe fn is_nan(a: __m512) -> __mmask16 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(a, a) }
    }
    #[inline(always)]
    unsafe fn mask_or(a: __mmask16, b: __mmask16) -> __mmask16 {
        a | b
    }
    #[inline(always)]
    unsafe fn any(m: __mmask16) -> bool {
        m != 0
    }
    #[inline(always)]
    unsafe fn select(m: __mmask16, t: __m512, f: __m512) -> __m512 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe { _mm512_mask_blend_ps(m, f, t) }
    }

    // The tails and reductions without the default's trip through a stack buffer (a
    // variable-length memcpy per tail): rows shorter than a vector, such as attention's 6-
    // and 11-key softmax rows, are all tail. Masked-off lanes are neither read nor written
    // (AVX-512 masking suppresses their faults), so nothing outside the slice is touched.
    #[inline(always)]
    unsafe fn load_tail(x: &[f32], fill: f32) -> __m512 {
        debug_assert!(x.len() <= 16);
        let m = ((1u32 << x.len()) - 1) as __mmask16;
        // SAFETY: AVX-512F is enabled (the trait's contract). The mask has exactly the first
        // `x.len()` (<= 16) lanes set, and masked-off lanes are neither read nor can fault, so only
        // `x` is read.
        unsafe { _mm512_mask_loadu_ps(_mm512_set1_ps(fill), m, x.as_ptr()) }
    }
    #[inline(always)]
    unsafe fn store_tail(y: &mut [f32], v: __m512) {
        debug_assert!(y.len() <= 16);
        let m = ((1u32 << y.len()) - 1) as __mmask16;
        // SAFETY: AVX-512F is enabled (the trait's contract). The mask has exactly the first
        // `y.len()` (<= 16) lanes set, and masked-off lanes are neither written nor can fault, so
        // only `y` is written.
        unsafe { _mm512_mask_storeu_ps(y.as_mut_ptr(), m, v) }
    }
    /// The default's pairwise tree (lane i + lane i + 8, then + 4, + 2, + 1), in registers:
    /// the same additions in the same order, so the same bits.
    #[inline(always)]
    unsafe fn reduce_add(v: __m512) -> f32 {
        // SAFETY: register-only lane ops; the caller has AVX-512F enabled (trait contract).
        unsafe {
            let lo = _mm512_castps512_ps256(v);
            let hi = _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(v)));
            let s8 = _mm256_add_ps(lo, hi);
            let s4 = _mm_add_ps(_mm256_castps256_ps128(s8), _mm256_extractf128_ps::<1>(s8));
            let s2 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
            _mm_cvtss_f32(_mm_add_ss(s2, _mm_shuffle_ps::<1>(s2, s2)))
        }
    }
}

entry_points!("avx512f", Avx512);
