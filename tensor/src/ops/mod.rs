//! Every forward op on tensors, one file per family. Backward helpers that autograd needs
//! (adjoint kernels) sit in a `backward` submodule beside their forward.

pub mod conv;
pub mod elementwise;
pub mod index;
pub mod matmul;
pub mod pool;
pub mod reduce;
pub mod rowwise;
