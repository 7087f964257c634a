//! Every differentiable op: one file per family, each op's forward and backward together.

pub mod conv;
pub mod elementwise;
pub mod index;
pub mod matmul;
pub mod pool;
pub mod reduce;
pub mod rowwise;
pub mod view;
