//! HumAIN: human-aware implicit social robot navigation, built on the humain-rs engine.
//!
//! Data flows one way: `world` writes a dataset; `data` reads it into batches; `model`
//! maps batches to plans; `train` and `eval` drive models over batches; `cli` wires them.

pub mod alloc_tuning;
pub mod cli;
pub mod data;
pub mod eval;
pub mod model;
pub mod plan;
pub mod report;
pub mod train;
pub mod world;
