//! HumAIN: human-aware implicit social robot navigation, built on the humain-rs engine.
//!
//! Data flows one way: the world (`humain-world`) writes a dataset in the contract of
//! `humain-schema`; `humain-data` reads it into batches; here, `model` maps batches to
//! plans; `train` and `eval` drive models over batches; `plan` streams a model on a robot;
//! `paper` runs the paper's experiments over both worlds and seeds; `report` draws; `cli`
//! wires them.

//!
//! Without the `workbench` feature (the edge build, docs/edge.md) only the planning side is
//! built: `model`, `mpc`, `plan`, `hst_mpc_planner`, `onnx`, `eval::metrics` and the `infer`
//! and `export` commands.

pub mod alloc_tuning;
pub mod cli;
pub mod error;
// Its metrics are in every build (the Python package scores plans with them); the rest
// of it is the workbench's.
pub mod eval;
pub mod hst_mpc_planner;
pub mod model;
pub mod mpc;
pub mod onnx;
#[cfg(feature = "workbench")]
pub mod paper;
pub mod plan;
#[cfg(feature = "workbench")]
pub mod report;
#[cfg(feature = "workbench")]
pub mod train;

pub use error::{Error, Result};
