//! Reverse-mode automatic differentiation over a dynamic graph.
//!
//! A [`Var`] wraps a tensor value. Each op computes its output with the tensor crate and,
//! when an input requires a gradient, records a backward closure beside it (see `ops/`, one
//! file per op family, forward and backward side by side). [`Var::backward`] sorts the graph
//! and runs the closures once, in reverse. [`no_grad`] turns recording off. An op without a
//! backward refuses inputs that require a gradient ([`humain_tensor::Error::NoBackward`]).

pub mod gradcheck;
pub mod graph;
pub mod ops;
pub mod var;

pub use graph::{is_grad_enabled, no_grad, Grads, NoGradGuard};
pub use humain_tensor::{DType, Error, Result, Tensor};
pub use var::{Var, VarId};
