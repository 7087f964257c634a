//! Raw compute on slices: no tensors, no allocation policy.
//!
//! Everything here works on plain `&[T]` / `&mut [T]` with explicit sizes and strides. The
//! tensor crate above decides layouts; this crate only computes.
//!
//! The [`Real`] trait is the one door: the tensor crate calls `T::gemm(..)`, `T::exp(..)` and
//! so on, and gets the SIMD, multithreaded path for `f32` and the plain (reference-grade)
//! path for `f64`, which gradient checks use.

#![warn(unsafe_op_in_unsafe_fn)]
#![warn(clippy::undocumented_unsafe_blocks, clippy::missing_safety_doc)]

pub mod awake;
pub mod config;
pub mod dispatch;
pub mod gemm;
pub mod im2col;
pub mod par;
pub mod precision;
pub mod real;
pub mod rng;
pub mod scalar;
pub mod scratch;
pub mod vector;

pub use dispatch::{isa, Isa};
pub use gemm::{MatMut, MatRef};
pub use precision::{matmul_precision, set_matmul_precision, MatmulPrecision};
pub use real::Real;
