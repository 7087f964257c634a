//! Tensors without gradients: shared storage, strided layouts, views, and every forward op.
//!
//! A [`Tensor`] is a [`Layout`] (shape, strides, offset) over reference-counted [`Storage`].
//! Views (reshape, permute, narrow, expand) share storage; ops produce new tensors. Every
//! shape or dtype problem is an [`Error`] naming the op and the shapes, never a panic.

pub mod dtype;
pub mod error;
pub mod layout;
pub mod ops;
pub mod prepared;
pub mod rng;
pub mod tensor;

pub use dtype::{DType, Elem, Storage};
pub use error::{Error, Result};
pub use layout::Layout;
pub use ops::conv::{Conv2dParams, ConvEpilogue};
pub use ops::elementwise::{Binary, Unary};
pub use ops::pool::Pool2d;
pub use prepared::Prepared;
pub use rng::Rng;
pub use tensor::Tensor;
