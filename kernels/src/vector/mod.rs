//! Vectorised f32 kernels behind `f32`'s [`crate::Real`] methods. Each has the plain generic
//! version in [`crate::scalar`] as its definition, which is also the `Isa::Scalar` path.
//!
//! Layout: `simd.rs` is the lane vocabulary, `math.rs` the per-lane approximations (with
//! their error bounds), `kernels.rs` the slice loops and reductions, all generic; `avx512.rs`
//! `avx2.rs` and `neon.rs` implement the lanes and instantiate everything under `#[target_feature]`.
//! Every entry point `foo_f32` runs on [`isa()`]; `foo_f32_with(isa, ..)` runs a chosen path
//! (so tests cover every path in one process) and panics if the CPU lacks it.

use crate::dispatch::{self, isa, Isa};
use crate::scalar;

// Generic code instantiated only by the x86-64 and aarch64 modules below; elsewhere the
// scalar definitions run and these are unused.
#[cfg_attr(
    not(any(target_arch = "x86_64", target_arch = "aarch64")),
    allow(dead_code)
)]
mod kernels;
#[cfg_attr(
    not(any(target_arch = "x86_64", target_arch = "aarch64")),
    allow(dead_code)
)]
mod math;
#[cfg_attr(
    not(any(target_arch = "x86_64", target_arch = "aarch64")),
    allow(dead_code)
)]
mod simd;

/// Defines, inside an ISA module, one `#[target_feature]` entry per kernel that inlines the
/// generic kernel with that module's lanes. The entries are safe functions: their only
/// requirement is the instruction set, so calling one from code without it (the
/// `dispatch!` below, after its CPU check) takes an `unsafe` block.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
macro_rules! entry_points {
    ($feature:literal, $S:ty) => {
        use super::kernels as k;
        #[target_feature(enable = $feature)]
        pub(crate) fn exp(x: &[f32], y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::exp::<$S>(x, y) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn tanh(x: &[f32], y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::tanh::<$S>(x, y) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn erf(x: &[f32], y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::erf::<$S>(x, y) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn gelu_tanh(x: &[f32], y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::gelu_tanh::<$S>(x, y) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn gelu_tanh_backward(x: &[f32], dy: &[f32], dx: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::gelu_tanh_backward::<$S>(x, dy, dx) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn gelu_erf(x: &[f32], y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::gelu_erf::<$S>(x, y) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn gelu_erf_backward(x: &[f32], dy: &[f32], dx: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::gelu_erf_backward::<$S>(x, dy, dx) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn softmax_rows(x: &[f32], cols: usize, y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::softmax_rows::<$S>(x, cols, y) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn softmax_rows_backward(y: &[f32], dy: &[f32], cols: usize, dx: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::softmax_rows_backward::<$S>(y, dy, cols, dx) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn layernorm_rows(
            x: &[f32],
            cols: usize,
            eps: f32,
            y: &mut [f32],
            mean: &mut [f32],
            rstd: &mut [f32],
        ) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::layernorm_rows::<$S>(x, cols, eps, y, mean, rstd) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn layernorm_rows_backward(
            x: &[f32],
            mean: &[f32],
            rstd: &[f32],
            dxhat: &[f32],
            cols: usize,
            dx: &mut [f32],
        ) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::layernorm_rows_backward::<$S>(x, mean, rstd, dxhat, cols, dx) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn sum(x: &[f32]) -> f32 {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::sum::<$S>(x) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn max(x: &[f32]) -> f32 {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::max::<$S>(x) }
        }
        #[target_feature(enable = $feature)]
        pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::dot::<$S>(a, b) }
        }
        #[cfg(test)]
        #[target_feature(enable = $feature)]
        pub(crate) fn normal_cdf(x: &[f32], y: &mut [f32]) {
            // SAFETY: compiled with `$feature`, the instruction set `$S`'s lanes need; the
            // kernel bounds every pointer access by its slices' lengths.
            unsafe { k::normal_cdf::<$S>(x, y) }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "aarch64")]
mod neon;

/// The path to run: `isa`, which must be one this CPU has (running an AVX-512 kernel on a
/// CPU without it would be undefined behaviour, so this is a hard check).
fn checked(isa: Isa) -> Isa {
    assert!(
        isa.available(),
        "vector kernels: {} requested but this CPU only has {}",
        isa.name(),
        dispatch::detected().name()
    );
    isa
}

/// `$name(args)` on the chosen path; `$scalar` is the definition, run for `Isa::Scalar`.
macro_rules! dispatch {
    ($isa:expr, $name:ident($($arg:expr),*), $scalar:expr) => {
        match checked($isa) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `checked` guarantees the CPU has AVX-512F.
            Isa::Avx512 => unsafe { avx512::$name($($arg),*) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `checked` guarantees the CPU has AVX2 and FMA.
            Isa::Avx2 => unsafe { avx2::$name($($arg),*) },
            #[cfg(target_arch = "aarch64")]
            // SAFETY: `checked` guarantees the CPU has NEON (every aarch64 CPU does).
            Isa::Neon => unsafe { neon::$name($($arg),*) },
            _ => $scalar,
        }
    };
}

pub fn exp_f32(x: &[f32], y: &mut [f32]) {
    exp_f32_with(isa(), x, y)
}
pub fn exp_f32_with(isa: Isa, x: &[f32], y: &mut [f32]) {
    dispatch!(isa, exp(x, y), scalar::map(x, y, f32::exp))
}

pub fn tanh_f32(x: &[f32], y: &mut [f32]) {
    tanh_f32_with(isa(), x, y)
}
pub fn tanh_f32_with(isa: Isa, x: &[f32], y: &mut [f32]) {
    dispatch!(isa, tanh(x, y), scalar::map(x, y, f32::tanh))
}

pub fn erf_f32(x: &[f32], y: &mut [f32]) {
    erf_f32_with(isa(), x, y)
}
pub fn erf_f32_with(isa: Isa, x: &[f32], y: &mut [f32]) {
    dispatch!(
        isa,
        erf(x, y),
        scalar::map(x, y, |v| scalar::erf_f64(v as f64) as f32)
    )
}

pub fn gelu_tanh_f32(x: &[f32], y: &mut [f32]) {
    gelu_tanh_f32_with(isa(), x, y)
}
pub fn gelu_tanh_f32_with(isa: Isa, x: &[f32], y: &mut [f32]) {
    dispatch!(isa, gelu_tanh(x, y), scalar::gelu_tanh(x, y))
}

pub fn gelu_tanh_backward_f32(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    gelu_tanh_backward_f32_with(isa(), x, dy, dx)
}
pub fn gelu_tanh_backward_f32_with(isa: Isa, x: &[f32], dy: &[f32], dx: &mut [f32]) {
    dispatch!(
        isa,
        gelu_tanh_backward(x, dy, dx),
        scalar::gelu_tanh_backward(x, dy, dx)
    )
}

pub fn gelu_erf_f32(x: &[f32], y: &mut [f32]) {
    gelu_erf_f32_with(isa(), x, y)
}
pub fn gelu_erf_f32_with(isa: Isa, x: &[f32], y: &mut [f32]) {
    dispatch!(isa, gelu_erf(x, y), scalar::gelu_erf(x, y))
}

pub fn gelu_erf_backward_f32(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    gelu_erf_backward_f32_with(isa(), x, dy, dx)
}
pub fn gelu_erf_backward_f32_with(isa: Isa, x: &[f32], dy: &[f32], dx: &mut [f32]) {
    dispatch!(
        isa,
        gelu_erf_backward(x, dy, dx),
        scalar::gelu_erf_backward(x, dy, dx)
    )
}

pub fn softmax_rows_f32(x: &[f32], cols: usize, y: &mut [f32]) {
    softmax_rows_f32_with(isa(), x, cols, y)
}
pub fn softmax_rows_f32_with(isa: Isa, x: &[f32], cols: usize, y: &mut [f32]) {
    dispatch!(
        isa,
        softmax_rows(x, cols, y),
        scalar::softmax_rows(x, cols, y)
    )
}

pub fn softmax_rows_backward_f32(y: &[f32], dy: &[f32], cols: usize, dx: &mut [f32]) {
    softmax_rows_backward_f32_with(isa(), y, dy, cols, dx)
}
pub fn softmax_rows_backward_f32_with(
    isa: Isa,
    y: &[f32],
    dy: &[f32],
    cols: usize,
    dx: &mut [f32],
) {
    dispatch!(
        isa,
        softmax_rows_backward(y, dy, cols, dx),
        scalar::softmax_rows_backward(y, dy, cols, dx)
    )
}

pub fn layernorm_rows_f32(
    x: &[f32],
    cols: usize,
    eps: f32,
    y: &mut [f32],
    mean: &mut [f32],
    rstd: &mut [f32],
) {
    layernorm_rows_f32_with(isa(), x, cols, eps, y, mean, rstd)
}
pub fn layernorm_rows_f32_with(
    isa: Isa,
    x: &[f32],
    cols: usize,
    eps: f32,
    y: &mut [f32],
    mean: &mut [f32],
    rstd: &mut [f32],
) {
    dispatch!(
        isa,
        layernorm_rows(x, cols, eps, y, mean, rstd),
        scalar::layernorm_rows(x, cols, eps, y, mean, rstd)
    )
}

pub fn layernorm_rows_backward_f32(
    x: &[f32],
    mean: &[f32],
    rstd: &[f32],
    dxhat: &[f32],
    cols: usize,
    dx: &mut [f32],
) {
    layernorm_rows_backward_f32_with(isa(), x, mean, rstd, dxhat, cols, dx)
}
pub fn layernorm_rows_backward_f32_with(
    isa: Isa,
    x: &[f32],
    mean: &[f32],
    rstd: &[f32],
    dxhat: &[f32],
    cols: usize,
    dx: &mut [f32],
) {
    dispatch!(
        isa,
        layernorm_rows_backward(x, mean, rstd, dxhat, cols, dx),
        scalar::layernorm_rows_backward(x, mean, rstd, dxhat, cols, dx)
    )
}

pub fn sum_f32(x: &[f32]) -> f32 {
    sum_f32_with(isa(), x)
}
pub fn sum_f32_with(isa: Isa, x: &[f32]) -> f32 {
    dispatch!(isa, sum(x), scalar::sum(x))
}

pub fn max_f32(x: &[f32]) -> f32 {
    max_f32_with(isa(), x)
}
pub fn max_f32_with(isa: Isa, x: &[f32]) -> f32 {
    dispatch!(isa, max(x), scalar::max_of(x))
}

pub fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    dot_f32_with(isa(), a, b)
}
pub fn dot_f32_with(isa: Isa, a: &[f32], b: &[f32]) -> f32 {
    dispatch!(isa, dot(a, b), scalar::dot(a, b))
}

// Last, so the `dispatch!` macro above is in scope there.
#[cfg(test)]
mod tests;
