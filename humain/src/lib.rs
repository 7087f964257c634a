//! HumAIN: human-aware implicit social robot navigation, built on the humain-rs engine.

pub mod cli;
pub mod eval;
pub mod model;
pub mod report;
