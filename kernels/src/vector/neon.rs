//! NEON lanes (4 x f32, aarch64's Advanced SIMD) and the `#[target_feature]` entry points
//! that instantiate the generic kernels with them.
//!
//! NEON is part of the aarch64 baseline, so these need no run-time check; the entry points
//! still carry `#[target_feature(enable = "neon")]` to state it. The lanes follow the x86
//! semantics that `math.rs` is written against: `min` / `max` return the second operand when
//! either is NaN (NEON's own `fmin` / `fmax` would return the NaN, and `fminnm` the number),
//! so the clamps pass a NaN through exactly as they do on AVX.

use super::simd::Simd;
use std::arch::aarch64::*;

#[derive(Clone, Copy)]
pub(crate) struct Neon;

impl Simd for Neon {
    type V = float32x4_t;
    /// All-ones / all-zeros lanes, as the compares produce them.
    type M = uint32x4_t;
    const LANES: usize = 4;

    #[inline(always)]
    unsafe fn splat(x: f32) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vdupq_n_f32(x) }
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> float32x4_t {
        // SAFETY: NEON is enabled and `p` valid for 4 f32 reads (the trait's contract).
        unsafe { vld1q_f32(p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: float32x4_t) {
        // SAFETY: NEON is enabled and `p` valid for 4 f32 writes (the trait's contract).
        unsafe { vst1q_f32(p, v) }
    }
    #[inline(always)]
    unsafe fn add(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vaddq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn sub(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vsubq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn mul(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vmulq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn div(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vdivq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn fma(a: float32x4_t, b: float32x4_t, c: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract). `vfmaq_f32(c, a,
        // b)` is c + a * b with one rounding (`fmla`).
        unsafe { vfmaq_f32(c, a, b) }
    }
    #[inline(always)]
    unsafe fn fnma(a: float32x4_t, b: float32x4_t, c: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract). `vfmsq_f32(c, a,
        // b)` is c - a * b with one rounding (`fmls`).
        unsafe { vfmsq_f32(c, a, b) }
    }
    #[inline(always)]
    unsafe fn min(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        // a < b ? a : b, which is x86's `minps`, NaN and signed-zero cases included.
        unsafe { vbslq_f32(vcltq_f32(a, b), a, b) }
    }
    #[inline(always)]
    unsafe fn max(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        // a > b ? a : b, which is x86's `maxps`.
        unsafe { vbslq_f32(vcgtq_f32(a, b), a, b) }
    }
    #[inline(always)]
    unsafe fn abs(a: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vabsq_f32(a) }
    }
    #[inline(always)]
    unsafe fn sign_bit(a: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe {
            vreinterpretq_f32_u32(vandq_u32(
                vreinterpretq_u32_f32(a),
                vdupq_n_u32(0x8000_0000),
            ))
        }
    }
    #[inline(always)]
    unsafe fn or_bits(a: float32x4_t, b: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe {
            vreinterpretq_f32_u32(vorrq_u32(
                vreinterpretq_u32_f32(a),
                vreinterpretq_u32_f32(b),
            ))
        }
    }
    #[inline(always)]
    unsafe fn round(a: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract). `frintn`: to
        // nearest, ties to even.
        unsafe { vrndnq_f32(a) }
    }
    #[inline(always)]
    unsafe fn pow2i(k: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe {
            let e = vaddq_s32(vcvtnq_s32_f32(k), vdupq_n_s32(127));
            vreinterpretq_f32_s32(vshlq_n_s32::<23>(e))
        }
    }
    #[inline(always)]
    unsafe fn lt(a: float32x4_t, b: float32x4_t) -> uint32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract). Ordered: false
        // when either is NaN.
        unsafe { vcltq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn gt(a: float32x4_t, b: float32x4_t) -> uint32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vcgtq_f32(a, b) }
    }
    #[inline(always)]
    unsafe fn is_nan(a: float32x4_t) -> uint32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract). NaN is the one
        // value not equal to itself.
        unsafe { vmvnq_u32(vceqq_f32(a, a)) }
    }
    #[inline(always)]
    unsafe fn mask_or(a: uint32x4_t, b: uint32x4_t) -> uint32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vorrq_u32(a, b) }
    }
    #[inline(always)]
    unsafe fn any(m: uint32x4_t) -> bool {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vmaxvq_u32(m) != 0 }
    }
    #[inline(always)]
    unsafe fn select(m: uint32x4_t, t: float32x4_t, f: float32x4_t) -> float32x4_t {
        // SAFETY: register-only lane ops; NEON is enabled (trait contract).
        unsafe { vbslq_f32(m, t, f) }
    }
}

entry_points!("neon", Neon);
