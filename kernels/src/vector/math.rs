//! The polynomial approximations behind the vector exp, tanh, erf and GELU kernels, written
//! once over [`Simd`] lanes.
//!
//! Coefficients are Chebyshev interpolants (near-minimax) derived by
//! `python3 kernels/tools/fit_math.py`, which also prints the error of each rounded f32
//! polynomial. The end-to-end bounds are the ones `tests.rs` enforces on both AVX2 and
//! AVX-512 against f64 references, over dense sweeps, random values and special values
//! (ulp = unit in the last place of the exact result, 2^-149 in the subnormal range);
//! "measured" is the largest error the sweeps of `accuracy_report` found:
//!
//! | function         | enforced bound                                  | measured  |
//! |------------------|-------------------------------------------------|-----------|
//! | exp              | 2 ulp, incl. subnormal results; exact 0 / +inf  | 0.96 ulp  |
//! | tanh             | 3 ulp; exact +-1 saturation, tanh(-0) = -0      | 1.28 ulp  |
//! | erf              | 3 ulp (so <= 1.8e-7 absolute)                   | 2.34 ulp  |
//! | Phi (normal cdf) | 4 ulp + effect of a 2^-22 relative change of v  | 0.70 of it|
//! | GELU tanh / erf, | 4 ulp + effect of a 2^-21 relative change of v  | <= 0.70   |
//! | and their grads  | + 7e-43 absolute (subnormal results)            | of it     |
//!
//! The "change of v" term is there because u = k (v + c v^3) and v / sqrt 2 are rounded
//! before the exp / erf: the result is then the exact function at a nearby input, which far
//! in a tail (e.g. gelu(-9) ~ 1e-17) is many ulp but a tiny absolute error. The left tails
//! are computed without cancellation (sigmoid form, erfc directly), so they keep their
//! relative accuracy down to the subnormals instead of flushing to 0 as 1 + tanh, 1 + erf do.

use super::simd::Simd;

/// Horner's rule with one FMA per coefficient; `c` highest degree first.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn poly<S: Simd>(x: S::V, c: &[f32]) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let mut acc = S::splat(c[0]);
        for &k in &c[1..] {
            acc = S::fma(acc, x, S::splat(k));
        }
        acc
    }
}

// ---------------------------------------------------------------------------------------
// exp
//
// e^x = 2^n e^r with n = round(x / ln 2) and r = x - n ln 2 in [-ln2/2, ln2/2], and
// e^r = 1 + r + r^2 p(r) (the two leading terms exact, so p only carries the small part).
// The scale 2^n is applied as two factors 2^n1 2^n2 so that n in [-150, 128] works without
// overflowing the exponent field: results down in the subnormal range round once, at the
// last multiply, and large inputs overflow to +inf naturally.

/// (e^r - 1 - r) / r^2 on [-ln2/2, ln2/2], degree 5, f32 evaluation error 6.1e-8 relative.
const EXP_P: [f32; 6] = [
    0.00019890981,
    0.001_393_364_2,
    0.0083333105,
    0.041_666_467,
    0.166_666_67,
    0.5,
];
/// ln 2 split so that n * LN2_HI is exact inside an FMA and LN2_LO carries the rest.
const LN2_HI: f32 = std::f32::consts::LN_2;
const LN2_LO: f32 = -1.904_654_3e-9;
/// Above this e^x is +inf in f32 (e^88.7228 = f32::MAX); clamping a bit beyond keeps +inf.
const EXP_MAX_ARG: f32 = 89.0;
/// Below this e^x rounds to 0 (e^-103.97 is the smallest subnormal).
const EXP_MIN_ARG: f32 = -104.0;

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn exp<S: Simd>(x: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        // Clamp with the limit first so a NaN x passes through (see `Simd::min`).
        let x = S::max(S::splat(EXP_MIN_ARG), S::min(S::splat(EXP_MAX_ARG), x));
        let n = S::round(S::mul(x, S::splat(std::f32::consts::LOG2_E)));
        let r = S::fnma(n, S::splat(LN2_HI), x);
        let r = S::fnma(n, S::splat(LN2_LO), r);
        let p = poly::<S>(r, &EXP_P);
        let er = S::add(S::fma(S::mul(r, r), p, r), S::splat(1.0));
        // n in [-150, 128]: halves in [-75, 64], each a valid normal power of two.
        let n1 = S::round(S::mul(n, S::splat(0.5)));
        let n2 = S::sub(n, n1);
        S::mul(S::mul(er, S::pow2i(n1)), S::pow2i(n2))
    }
}

// ---------------------------------------------------------------------------------------
// tanh
//
// |x| < 0.625: tanh x = x + x^3 p(x^2), accurate to the last bit near 0 (no cancellation).
// Otherwise tanh|x| = 1 - 2 / (e^{2|x|} + 1): there tanh >= 0.55, so the subtraction loses
// at most a bit, and it saturates to exactly 1 once e^{2|x|} is large (or +inf).

/// (tanh(x)/x - 1) / x^2 in s = x^2 on [0, 0.625^2], degree 5, f32 error 8.7e-8 relative.
const TANH_P: [f32; 6] = [
    0.002_292_744_8,
    -0.008_343_945,
    0.021_768_918,
    -0.053_959_258,
    0.133_333_04,
    -0.333_333_34,
];
const TANH_SMALL: f32 = 0.625;

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn tanh<S: Simd>(x: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        // Both branches on |x|, the sign put back last (which also keeps tanh(-0) = -0).
        let a = S::abs(x);
        let s = S::mul(a, a);
        let small = S::fma(S::mul(a, s), poly::<S>(s, &TANH_P), a);
        let e = exp::<S>(S::add(a, a));
        let big = S::sub(
            S::splat(1.0),
            S::div(S::splat(2.0), S::add(e, S::splat(1.0))),
        );
        let t = S::select(S::lt(a, S::splat(TANH_SMALL)), small, big);
        S::or_bits(t, S::sign_bit(x))
    }
}

// ---------------------------------------------------------------------------------------
// erf, and the normal cdf Phi
//
// |x| < 1: erf x = x p(x^2).
// |x| >= 1: erfc x = e^{-x^2} q(t) with t = 1/(1 + x/2). q = e^{x^2} erfc x is smooth and
// slowly varying (0.43 at 1, 0.055 at 10), and the map to t makes it nearly polynomial over
// the whole tail [1, 10.1], beyond which e^{-x^2} underflows. Having erfc directly (not as
// 1 - erf) is what gives Phi(x) = erfc(-x/sqrt2)/2 full relative accuracy far into the left
// tail, where GELU-erf needs it. e^{-x^2} uses x^2 = hi + lo exactly (FMA), because the
// rounding error of x^2 alone would be amplified by x^2 (1e-5 relative at x = 9).

/// erf(x)/x in s = x^2 on [0, 1], degree 6, f32 error 1.2e-7 relative. (The constant term
/// is the fit's, one ulp from 2/sqrt(pi); the fit spreads its error that way.)
#[allow(clippy::approx_constant)]
const ERF_P: [f32; 7] = [
    7.875_875e-5,
    -0.000_801_686_43,
    0.0051890872,
    -0.026_854_211,
    0.112_835_94,
    -0.376_126_26,
    1.128_379_1,
];
/// e^{x^2} erfc(x) in t = 1/(1 + x/2), x in [1, 10.1], degree 8, f32 error 1.2e-7 relative.
const ERFC_Q: [f32; 9] = [
    0.074_468_66,
    -0.164_023_43,
    -0.004_220_061_5,
    0.127_977_37,
    0.147_444_26,
    0.256_038_34,
    0.280_453_68,
    0.282_251_18,
    -6.2084628e-06,
];
/// Where the tail fit ends; erfc(10.1) ~ 1e-46 is below every f32.
const ERFC_MAX_ARG: f32 = 10.1;

/// e^{-x^2} for x >= 0, with x^2 split exactly as hi + lo (see above).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn exp_neg_sq<S: Simd>(x: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let hi = S::mul(x, x);
        let lo = S::fma(x, x, S::sub(S::splat(0.0), hi));
        let e = exp::<S>(S::sub(S::splat(0.0), hi));
        // e^{-hi-lo} = e^{-hi} (1 - lo), |lo| < 2^-24 hi.
        S::fnma(e, lo, e)
    }
}

/// q(t) = e^{a^2} erfc(a) for a >= 1 (larger a, incl. +inf, clamped to the end of the fit).
/// Insensitive to rounding in a, unlike the e^{-a^2} factor, which callers compute.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn erfc_q<S: Simd>(a: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let a = S::min(S::splat(ERFC_MAX_ARG), a);
        let t = S::div(S::splat(1.0), S::fma(a, S::splat(0.5), S::splat(1.0)));
        poly::<S>(t, &ERFC_Q)
    }
}

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn erf<S: Simd>(x: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let a = S::abs(x);
        let small = S::mul(x, poly::<S>(S::mul(x, x), &ERF_P));
        let erfc = S::mul(
            exp_neg_sq::<S>(S::min(S::splat(ERFC_MAX_ARG), a)),
            erfc_q::<S>(a),
        );
        let big = S::or_bits(S::sub(S::splat(1.0), erfc), S::sign_bit(x));
        S::select(S::lt(a, S::splat(1.0)), small, big)
    }
}

/// e^{-v^2/2}, from v itself (not from a rounded v/sqrt2) with v^2 = hi + lo split exactly.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn exp_neg_half_sq<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        // Beyond |v| = 14.5 the result (< e^-105) is exactly 0 in f32; clamping keeps v^2 finite.
        let a = S::min(S::splat(14.5), S::abs(v));
        let hi = S::mul(a, a);
        let lo = S::fma(a, a, S::sub(S::splat(0.0), hi));
        let e = exp::<S>(S::mul(hi, S::splat(-0.5)));
        S::fnma(e, S::mul(lo, S::splat(0.5)), e)
    }
}

/// Phi(v) = (1 + erf(v / sqrt 2)) / 2, the standard normal cdf, given e = e^{-v^2/2}.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn normal_cdf_with<S: Simd>(v: S::V, e: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let z = S::mul(v, S::splat(std::f32::consts::FRAC_1_SQRT_2));
        let a = S::abs(z);
        let half = S::splat(0.5);
        // |z| < 1: 1/2 + z p(z^2) / 2.
        let small = S::fma(S::mul(z, half), poly::<S>(S::mul(z, z), &ERF_P), half);
        // |z| >= 1: erfc(|z|) / 2 is Phi(v) for v < 0 and 1 - Phi(v) for v > 0.
        let tail = S::mul(S::mul(e, erfc_q::<S>(a)), half);
        let big = S::select(S::lt(z, S::splat(0.0)), tail, S::sub(S::splat(1.0), tail));
        S::select(S::lt(a, S::splat(1.0)), small, big)
    }
}

/// 1 / sqrt(2 pi), the normal density at 0.
const INV_SQRT_2PI: f32 = 0.398_942_3;

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[cfg(test)]
#[inline(always)]
pub(crate) unsafe fn normal_cdf<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe { normal_cdf_with::<S>(v, exp_neg_half_sq::<S>(v)) }
}

// ---------------------------------------------------------------------------------------
// GELU
//
// tanh form: 0.5 v (1 + tanh u), u = sqrt(2/pi) (v + 0.044715 v^3). Since
// 0.5 (1 + tanh u) = sigmoid(2u), gelu = v sigmoid(2u): one exp, no cancellation for
// negative v (the textbook form loses all digits of 1 + tanh u there).

const SQRT_2_OVER_PI: f32 = 0.797_884_6;
const GELU_C: f32 = 0.044_715;

/// u = sqrt(2/pi) v (1 + c v^2).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn gelu_u<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let w = S::mul(v, v);
        S::mul(
            S::mul(v, S::splat(SQRT_2_OVER_PI)),
            S::fma(w, S::splat(GELU_C), S::splat(1.0)),
        )
    }
}

/// sigmoid(2u) and 1 - sigmoid(2u), from a = e^{-2|u|} in (0, 1]: never overflows, and
/// underflows gracefully (through the subnormals) in the far tails.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
unsafe fn sigmoid2<S: Simd>(u: S::V) -> (S::V, S::V) {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let a = exp::<S>(S::mul(S::abs(u), S::splat(-2.0)));
        let r = S::div(S::splat(1.0), S::add(S::splat(1.0), a));
        let ar = S::mul(a, r);
        let pos = S::gt(u, S::splat(0.0));
        (S::select(pos, r, ar), S::select(pos, ar, r))
    }
}

/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_tanh<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe { S::mul(v, sigmoid2::<S>(gelu_u::<S>(v)).0) }
}

/// d gelu_tanh / dv. With s = sigmoid(2u) = 0.5 (1 + tanh u), 1 - tanh^2 u = 4 s (1 - s):
/// d = s (1 + 2 v (1 - s) u'), u' = sqrt(2/pi) (1 + 3 c v^2).
/// Where |2u| > 200 the derivative is exactly 0 or 1 in f32 (the correction is below
/// e^-190); those lanes are set, which keeps inf * 0 out of the formula for huge |v|.
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_tanh_grad<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let u = gelu_u::<S>(v);
        let (s, sc) = sigmoid2::<S>(u);
        let w = S::mul(v, v);
        let du = S::mul(
            S::splat(SQRT_2_OVER_PI),
            S::fma(w, S::splat(3.0 * GELU_C), S::splat(1.0)),
        );
        let k = S::mul(S::mul(S::add(v, v), du), sc);
        let d = S::mul(s, S::add(S::splat(1.0), k));
        let lim = S::splat(100.0);
        let d = S::select(S::lt(u, S::sub(S::splat(0.0), lim)), S::splat(0.0), d);
        S::select(S::gt(u, lim), S::splat(1.0), d)
    }
}

/// erf form: gelu = v Phi(v).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_erf<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe { S::mul(v, normal_cdf_with::<S>(v, exp_neg_half_sq::<S>(v))) }
}

/// d gelu_erf / dv = Phi(v) + v phi(v), phi(v) = e^{-v^2/2} / sqrt(2 pi).
///
/// # Safety
/// `S`'s instruction set must be enabled in the calling code (see [`Simd`]).
#[inline(always)]
pub(crate) unsafe fn gelu_erf_grad<S: Simd>(v: S::V) -> S::V {
    // SAFETY: lane arithmetic only, no memory access; the caller has `S`'s instruction set enabled
    // (this function's contract).
    unsafe {
        let e = exp_neg_half_sq::<S>(v);
        let pdf = S::mul(e, S::splat(INV_SQRT_2PI));
        S::fma(v, pdf, normal_cdf_with::<S>(v, e))
    }
}
